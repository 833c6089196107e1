#!/usr/bin/env bash
# Create (once) and reuse the Python venv used by model/ (export, eval, bench, train).
# Location: ${PLPP_CACHE:-$HOME/.cache/plpp}/venv-model
# Idempotent: re-running is cheap when model/requirements.txt did not change.
# Prints the venv's python path on the last line of stdout.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CACHE="${PLPP_CACHE:-$HOME/.cache/plpp}"
VENV="$CACHE/venv-model"
REQ="$ROOT/model/requirements.txt"
STAMP="$VENV/.requirements.sha256"
PY="${PYTHON:-python3}"

mkdir -p "$CACHE"
want="$(sha256sum "$REQ" | cut -d' ' -f1)"
if [ -x "$VENV/bin/python" ] && [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ]; then
    echo "venv-model up to date: $VENV" >&2
    echo "$VENV/bin/python"
    exit 0
fi
if [ ! -x "$VENV/bin/python" ]; then
    echo "creating $VENV" >&2
    "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --disable-pip-version-check -q --upgrade pip >&2
"$VENV/bin/python" -m pip install --disable-pip-version-check --progress-bar off -r "$REQ" >&2
"$VENV/bin/python" -c "import torch, onnx, onnxruntime, numpy; print('torch', torch.__version__, 'onnx', onnx.__version__, 'ort', onnxruntime.__version__, 'numpy', numpy.__version__)" >&2
echo "$want" > "$STAMP"
echo "$VENV/bin/python"
