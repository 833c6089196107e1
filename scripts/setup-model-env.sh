#!/usr/bin/env bash
# Create (once) and reuse the Python venv used by model/ (export, eval, bench, train).
# Location: ${PLPP_CACHE:-$HOME/.cache/plpp}/venv-model (torch: ~5.5 GB of wheels;
# scripts/setup-onnx-env.sh is the small venv for the tools that need no torch).
# Idempotent: re-running is cheap when model/requirements.txt did not change.
# Prints the venv's python path on the last line of stdout.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
exec "$ROOT/scripts/setup-venv.sh" venv-model "$ROOT/model/requirements.txt" torch,onnx,onnxruntime,numpy
