#!/usr/bin/env bash
# Fetch (once) the OpenVINO runtime the Rust side loads at run time (the
# openvino crate's runtime-linking): the C API, the core, the CPU plugin and
# the ONNX frontend from the openvino wheel on PyPI, into
#
#   ${PLPP_CACHE:-$HOME/.cache/plpp}/openvino/<version>/libopenvino_c.so.<abi>
#
# Idempotent: does nothing when the libraries are already there. Needs
# python3 with pip (nothing is installed: the wheel is only downloaded and
# unzipped). The Rust side looks for PLPP_OPENVINO_LIB first, then this path.
# Prints the C library's path on the last line of stdout.
set -euo pipefail
VERSION="2026.5.0"
ABI="2650"
CACHE="${PLPP_CACHE:-$HOME/.cache/plpp}"
DEST="$CACHE/openvino/$VERSION"
LIB="$DEST/libopenvino_c.so.$ABI"
PY="${PYTHON:-python3}"

if [ -s "$LIB" ] && [ -s "$DEST/libopenvino_intel_cpu_plugin.so" ]; then
    echo "openvino $VERSION already at $DEST" >&2
    echo "$LIB"
    exit 0
fi
mkdir -p "$CACHE/wheels" "$DEST"
wheel="$(ls "$CACHE/wheels"/openvino-"$VERSION"-*.whl 2>/dev/null | head -n1 || true)"
if [ -z "$wheel" ]; then
    echo "downloading the openvino==$VERSION wheel into $CACHE/wheels" >&2
    "$PY" -m pip download --disable-pip-version-check --no-deps --only-binary=:all: \
        --progress-bar off -d "$CACHE/wheels" "openvino==$VERSION" >&2
    wheel="$(ls "$CACHE/wheels"/openvino-"$VERSION"-*.whl | head -n1)"
fi
# Only what CPU inference of an ONNX file needs (the GPU and NPU plugins and
# the other frontends are left in the wheel).
"$PY" - "$wheel" "$DEST" "$ABI" <<'PYEOF'
import os, shutil, sys, zipfile
wheel, dest, abi = sys.argv[1:4]
want = [f"libopenvino.so.{abi}", f"libopenvino_c.so.{abi}", f"libopenvino_onnx_frontend.so.{abi}",
        "libopenvino_intel_cpu_plugin.so", "libopenvino_auto_plugin.so", "libopenvino_hetero_plugin.so",
        "libopenvino_auto_batch_plugin.so", "libtbb.so.12", "libtbbbind_2_5.so.3", "libtbbmalloc.so.2",
        "libhwloc.so.15"]
with zipfile.ZipFile(wheel) as z:
    names = set(z.namelist())
    # The C library last: its presence marks a complete extraction.
    for name in sorted(want, key=lambda n: n.startswith("libopenvino_c.")):
        member = "openvino/libs/" + name
        if member not in names:
            sys.exit(f"{wheel} has no {member}")
        target = os.path.join(dest, name)
        with z.open(member) as src, open(target + ".part", "wb") as out:
            shutil.copyfileobj(src, out)
        os.replace(target + ".part", target)
PYEOF
echo "extracted openvino $VERSION into $DEST" >&2
echo "$LIB"
