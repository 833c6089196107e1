#!/usr/bin/env bash
# Fetch (once) the ONNX Runtime shared library the Rust side loads at run time
# (ort's load-dynamic): the CPU build inside the onnxruntime wheel on PyPI.
#
#   ${PLPP_CACHE:-$HOME/.cache/plpp}/ort/libonnxruntime.so.1.32.0
#
# Idempotent: does nothing when the library is already there. Needs python3
# with pip (nothing is installed: the wheel is only downloaded and unzipped).
# The Rust side looks for ORT_DYLIB_PATH first, then this path.
# Prints the library's path on the last line of stdout.
set -euo pipefail
VERSION="1.32.0"
CACHE="${PLPP_CACHE:-$HOME/.cache/plpp}"
DEST="$CACHE/ort"
LIB="$DEST/libonnxruntime.so.$VERSION"
PY="${PYTHON:-python3}"

if [ -s "$LIB" ]; then
    echo "onnxruntime $VERSION already at $LIB" >&2
    echo "$LIB"
    exit 0
fi
mkdir -p "$CACHE/wheels" "$DEST"
wheel="$(ls "$CACHE/wheels"/onnxruntime-"$VERSION"-*.whl 2>/dev/null | head -n1 || true)"
if [ -z "$wheel" ]; then
    echo "downloading the onnxruntime==$VERSION wheel into $CACHE/wheels" >&2
    "$PY" -m pip download --disable-pip-version-check --no-deps --only-binary=:all: \
        --progress-bar off -d "$CACHE/wheels" "onnxruntime==$VERSION" >&2
    wheel="$(ls "$CACHE/wheels"/onnxruntime-"$VERSION"-*.whl | head -n1)"
fi
# A wheel is a zip file; python's zipfile avoids needing unzip on the machine.
"$PY" - "$wheel" "$LIB" <<'PYEOF'
import shutil, sys, zipfile
wheel, dest = sys.argv[1], sys.argv[2]
member = "onnxruntime/capi/" + dest.rsplit("/", 1)[1]
with zipfile.ZipFile(wheel) as z, z.open(member) as src, open(dest + ".part", "wb") as out:
    shutil.copyfileobj(src, out)
import os
os.replace(dest + ".part", dest)
PYEOF
echo "extracted $LIB" >&2
echo "$LIB"
