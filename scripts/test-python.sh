#!/usr/bin/env bash
# The Python client's tests (clients/python) against live servers:
#
#   scripts/test-python.sh [PYTEST ARGS...]
#
# Builds target/release/plpp as `cargo test --release` does (the fixtures start
# `plpp serve` from it), makes or reuses a venv in
# ${PLPP_CACHE:-~/.cache/plpp}/python-client-venv, `pip install`s ./clients/python[test] into it (again whenever the
# client's files or proto/plpp.proto change: the wheel's stubs are
# generated from the proto when it is built), then runs pytest on
# clients/python/tests. Called by scripts/test.sh after cargo test.
set -euo pipefail
cd "$(dirname "$0")/.."
CACHE=${PLPP_CACHE:-$HOME/.cache/plpp}
VENV=$CACHE/python-client-venv
PY=${PYTHON:-python3}
ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(scripts/setup-ort.sh | tail -n1)}"
export ORT_DYLIB_PATH

# The binary `cargo test --release` builds (for the Rust tests'
# CARGO_BIN_EXE_plpp): after scripts/test.sh's cargo test this is a no-op,
# where `cargo build --bin plpp` would build the dependencies again without
# the dev-dependencies' features (minutes on CI's two cores).
cargo test --release --locked --no-run --quiet
export PLPP_BIN=${CARGO_TARGET_DIR:-$PWD/target}/release/plpp

# What the installed client was built from: the proto and the package's files.
stamp=$( { sha256sum proto/plpp.proto
           find clients/python -type f ! -path '*/__pycache__/*' ! -path '*/.pytest_cache/*' -print0 \
               | sort -z | xargs -0 sha256sum; } | sha256sum | cut -c1-16)
if [ ! -x "$VENV/bin/python" ]; then
    echo "test-python: making the venv $VENV" >&2
    mkdir -p "$CACHE"
    "$PY" -m venv "$VENV" || { echo "test-python: $PY -m venv failed (Debian: apt-get install python3-venv)" >&2; exit 1; }
fi
if [ "$(cat "$VENV/.plpp-client-stamp" 2>/dev/null)" != "$stamp" ]; then
    echo "test-python: pip install ./clients/python[test] into $VENV" >&2
    rm -f "$VENV/.plpp-client-stamp"
    # Uninstalled first: pip would keep an installed copy of the same version.
    "$VENV/bin/pip" uninstall -q -y plpp-client >/dev/null 2>&1 || true
    "$VENV/bin/pip" install -q --disable-pip-version-check './clients/python[test]' >&2
    printf '%s' "$stamp" >"$VENV/.plpp-client-stamp"
fi
"$VENV/bin/python" -c 'import plpp_client, grpc; print("test-python: plpp-client", plpp_client.__version__, "grpcio", grpc.__version__)'
cd clients/python
exec "$VENV/bin/python" -m pytest -p no:cacheprovider "$@" tests
