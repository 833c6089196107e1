#!/usr/bin/env bash
# The default model's throughput on each CPU backend (issue 32): for
# `--backend ort` and then `--backend openvino --precision f32` (bf16 where
# the CPU computes it: set PRECISIONS), `plpp serve` with the default model
# on loopback under closed-loop gRPC Estimate load from 1 to 4 clients
# (KITTI frames, 4-beam GDC), then `plpp relabel` on the first RELABEL_FRAMES
# frames. Prints loadgen's table per backend and relabel's last line.
# usage: loadtest/backends.sh [BIN]
#   (env: KITTI=../shared/kitti/odometry CLIENTS=1,2,3,4 PER_CLIENT=2 RELABEL_FRAMES=4)
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/plpp}
MODEL=${MODEL:-models/psmnet_kitti2015.onnx}
LOADGEN=${LOADGEN:-target/release/examples/loadgen}
KITTI=${KITTI:-../shared/kitti/odometry}
CLIENTS=${CLIENTS:-1,2,3,4} PER_CLIENT=${PER_CLIENT:-2} RELABEL_FRAMES=${RELABEL_FRAMES:-4}
[ -d "$KITTI/image_2" ] || { echo "KITTI frames not found at $KITTI (set KITTI)" >&2; exit 1; }
ids=$(ls "$KITTI/image_2" | head -n "$RELABEL_FRAMES" | sed 's/\.png$//' | paste -sd, -)
echo "CPU: $(grep -m1 '^model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//'), $(nproc) cores"
for backend in "ort" "openvino --precision f32"; do
  OUT=$(mktemp -d)
  echo "== --backend $backend: serve, closed loop, clients $CLIENTS x $PER_CLIENT requests"
  # shellcheck disable=SC2086 # the flags are words
  SERVE_FLAGS="--backend $backend" . loadtest/serve-bg.sh
  RUST_LOG=warn "$LOADGEN" --target "$GRPC" --protocol grpc --call estimate --kitti "$KITTI" \
    --clients "$CLIENTS" --requests-per-client "$PER_CLIENT" --deadline-s 600
  kill $SERVER_PID; wait $SERVER_PID 2>/dev/null || true
  trap - EXIT
  echo "== --backend $backend: relabel $ids"
  # shellcheck disable=SC2086
  "$BIN" relabel --kitti "$KITTI" --out "$OUT/relabel" --ids "$ids" --model "$MODEL" \
    --backend $backend 2>&1 | tail -n 1
  rm -rf "$OUT"
done
