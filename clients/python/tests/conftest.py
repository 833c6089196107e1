"""Live plpp servers for the client's tests: `target/release/plpp serve` with
the tiny model (models/tiny_random.onnx, ONNX Runtime) on free loopback
ports, started by a fixture and stopped (SIGTERM) after the tests.

PLPP_BIN names another binary; scripts/test-python.sh builds the release one
and exports ORT_DYLIB_PATH (else the server looks in ${PLPP_CACHE}/ort).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
KITTI = ROOT / "tests" / "data" / "kitti"
FRAME_ID = "050004"
TINY_MODEL = ROOT / "models" / "tiny_random.onnx"
TOKEN = "python-client-test-token-0123456789"


def plpp_bin() -> Path:
    p = Path(os.environ.get("PLPP_BIN", ROOT / "target" / "release" / "plpp"))
    if not p.is_file():
        pytest.fail(f"{p} not found: build it (cargo build --bin plpp) or run scripts/test-python.sh")
    return p


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def clean_env() -> dict:
    """The environment without PLPP_* settings that would change the server
    (PLPP_CACHE stays: the ONNX Runtime library may be found there)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PLPP_") or k == "PLPP_CACHE"}
    env.setdefault("RUST_LOG", "warn")
    return env


class Server:
    """One `plpp serve` process; `grpc` is host:port, `http` its REST base URL."""

    def __init__(self, *args: str, scheme: str = "http"):
        self.grpc_port, self.http_port = free_port(), free_port()
        self.grpc = f"127.0.0.1:{self.grpc_port}"
        self.http = f"{scheme}://127.0.0.1:{self.http_port}"
        self.log = tempfile.NamedTemporaryFile(prefix="plpp-serve-", suffix=".log", delete=False)
        cmd = [
            str(plpp_bin()),
            "serve",
            "--model", str(TINY_MODEL),
            "--backend", "ort",
            "--grpc-addr", self.grpc,
            "--http-addr", f"127.0.0.1:{self.http_port}",
            "--intra-op-threads", "1",
            "--shutdown-grace-s", "5",
            *args,
        ]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=clean_env(), stdout=self.log, stderr=subprocess.STDOUT)

    def logs(self) -> str:
        return Path(self.log.name).read_text(errors="replace")[-4000:]

    def wait_listening(self, timeout: float = 60.0) -> None:
        """Until the gRPC port accepts connections (readiness is the
        client's to check: wait_ready)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                pytest.fail(f"plpp serve exited {self.proc.returncode}:\n{self.logs()}")
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", self.grpc_port)) == 0:
                    return
            time.sleep(0.05)
        pytest.fail(f"plpp serve not listening after {timeout} s:\n{self.logs()}")

    def metrics(self, token: str | None = None) -> str:
        req = urllib.request.Request(f"http://127.0.0.1:{self.http_port}/metrics")
        if token:
            req.add_header("authorization", f"Bearer {token}")
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.read().decode()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        os.unlink(self.log.name)


def start(*args: str, token: str | None = None, tls=None) -> Server:
    from plpp_client import Client

    s = Server(*args)
    s.wait_listening()
    with Client(s.grpc, token=token, tls=tls, tls_server_name="localhost" if tls else None) as c:
        c.wait_ready(timeout=60)
    return s


@pytest.fixture(scope="session")
def server():
    s = start("--gdc-workers", "1")
    yield s
    s.stop()


@pytest.fixture(scope="session")
def overloaded():
    """One model run and one GDC request at a time, nothing queued behind
    them: a second request at once is refused (RESOURCE_EXHAUSTED)."""
    s = start("--gdc-workers", "1", "--queue-capacity", "1", "--gdc-queue-capacity", "1", "--max-batch-size", "1")
    yield s
    s.stop()


@pytest.fixture(scope="session")
def tls_files(tmp_path_factory):
    """A self-signed certificate for localhost and 127.0.0.1 (openssl)."""
    d = tmp_path_factory.mktemp("tls")
    cert, key = d / "cert.pem", d / "key.pem"
    r = subprocess.run(
        [
            "openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
            "-nodes", "-days", "2", "-subj", "/CN=localhost",
            "-addext", "subjectAltName=DNS:localhost,IP:127.0.0.1",
            "-keyout", str(key), "-out", str(cert),
        ],
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        pytest.fail(f"openssl req failed: {r.stderr}")
    return cert, key


@pytest.fixture(scope="session")
def secured(tmp_path_factory, tls_files):
    """TLS and a bearer token (--auth-token-file)."""
    cert, key = tls_files
    tokens = tmp_path_factory.mktemp("auth") / "tokens"
    tokens.write_text(f"# test token\n{TOKEN}\n")
    s = start(
        "--gdc-workers", "1", "--tls-cert", str(cert), "--tls-key", str(key), "--auth-token-file", str(tokens),
        token=TOKEN, tls=cert,
    )
    yield s
    s.stop()


@pytest.fixture(scope="session")
def frame_files():
    """The KITTI frame committed in tests/data/kitti."""
    return {
        "left": KITTI / "image_2" / f"{FRAME_ID}.png",
        "right": KITTI / "image_3" / f"{FRAME_ID}.png",
        "calib": KITTI / "calib" / f"{FRAME_ID}.txt",
        "lidar": KITTI / "velodyne" / f"{FRAME_ID}.bin",
    }


def run_cli(*args: str) -> subprocess.CompletedProcess:
    r = subprocess.run([str(plpp_bin()), *args], cwd=ROOT, env=clean_env(), capture_output=True, text=True)
    assert r.returncode == 0, f"plpp {' '.join(args)} exited {r.returncode}:\n{r.stderr[-3000:]}"
    return r
