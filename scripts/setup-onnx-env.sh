#!/usr/bin/env bash
# Create (once) and reuse the small Python venv for ONNX graph surgery and
# checks without torch (model/requirements-onnx.txt: onnx, onnxruntime,
# openvino, numpy, pillow; ~200 MB): model/confidence.py, confidence_maps.py,
# tiny_v2.py, center_cost.py, set_metadata.py, bench_ov.py, eval.py.
# Location: ${PLPP_CACHE:-$HOME/.cache/plpp}/venv-onnx
# Idempotent: re-running is cheap when model/requirements-onnx.txt did not change.
# Prints the venv's python path on the last line of stdout.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
exec "$ROOT/scripts/setup-venv.sh" venv-onnx "$ROOT/model/requirements-onnx.txt" onnx,onnxruntime,openvino,numpy
