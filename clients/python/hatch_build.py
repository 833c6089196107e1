"""Build hook: the gRPC stubs, generated from proto/plpp.proto at build time.

The wheel gets plpp_client/_proto/plpp_pb2.py, plpp_pb2.pyi and
plpp_pb2_grpc.py, made by grpcio-tools (a build requirement, pinned in
pyproject.toml) from the checkout's proto/plpp.proto. Nothing generated is
committed, so the client cannot drift from the server's proto. An sdist
carries a copy of the proto (proto/plpp.proto inside it) so that a wheel
built from the sdist alone finds it. PLPP_PROTO names another proto file.
"""

import os
import re
import tempfile
from pathlib import Path

from hatchling.builders.hooks.plugin.interface import BuildHookInterface

PROTO_NAME = "plpp.proto"


def find_proto(root: Path) -> Path:
    candidates = []
    if os.environ.get("PLPP_PROTO"):
        candidates.append(Path(os.environ["PLPP_PROTO"]))
    # In an sdist: its own copy. In the checkout: the repository's proto/.
    candidates += [root / "proto" / PROTO_NAME, root.parent.parent / "proto" / PROTO_NAME]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    raise RuntimeError(
        "plpp-client build: proto/plpp.proto not found (looked at "
        + ", ".join(str(c) for c in candidates)
        + "); build from the plpp checkout (pip install ./clients/python) or set PLPP_PROTO"
    )


def generate(proto: Path, out: Path) -> None:
    from grpc_tools import protoc  # the build requirement

    import grpc_tools

    include = Path(grpc_tools.__file__).parent / "_proto"
    args = [
        "grpc_tools.protoc",
        f"-I{proto.parent}",
        f"-I{include}",
        f"--python_out={out}",
        f"--pyi_out={out}",
        f"--grpc_python_out={out}",
        str(proto),
    ]
    if protoc.main(args) != 0:
        raise RuntimeError(f"plpp-client build: grpc_tools.protoc failed on {proto}")
    # grpc's plugin imports the messages as a top-level module; inside the
    # package the import must be relative.
    grpc_py = out / "plpp_pb2_grpc.py"
    text, n = re.subn(
        r"^import plpp_pb2 as plpp__pb2$",
        "from . import plpp_pb2 as plpp__pb2",
        grpc_py.read_text(),
        flags=re.M,
    )
    if n != 1:
        raise RuntimeError("plpp-client build: unexpected import line in plpp_pb2_grpc.py")
    grpc_py.write_text(text)


class CustomBuildHook(BuildHookInterface):
    def initialize(self, version, build_data):
        proto = find_proto(Path(self.root))
        if self.target_name == "sdist":
            build_data["force_include"][str(proto)] = f"proto/{PROTO_NAME}"
            return
        self._tmp = tempfile.TemporaryDirectory(prefix="plpp-client-proto-")
        out = Path(self._tmp.name)
        generate(proto, out)
        for name in ("plpp_pb2.py", "plpp_pb2.pyi", "plpp_pb2_grpc.py"):
            build_data["force_include"][str(out / name)] = f"plpp_client/_proto/{name}"

    def finalize(self, version, build_data, artifact_path):
        tmp = getattr(self, "_tmp", None)
        if tmp is not None:
            tmp.cleanup()
