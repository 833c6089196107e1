#!/usr/bin/env bash
# The main job on a fresh machine: fetch the ONNX Runtime library (cached),
# build, write a synthetic KITTI-layout frame with known depth, estimate its
# depth with the built-in default model, correct it with a simulated 4-beam
# LiDAR (GDC) and print the per-range error tables before and after.
# Usage: scripts/demo.sh [OUTPUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(scripts/setup-ort.sh | tail -n1)}"
export ORT_DYLIB_PATH
cargo build --release --locked --bin plpp
out="${1:-$(mktemp -d)}"
plpp=target/release/plpp
f="$out/frame"
$plpp sample --out "$f"
$plpp estimate --left "$f/image_2/000000.png" --right "$f/image_3/000000.png" \
    --calib "$f/calib/000000.txt" --out "$out/depth.npy"
echo "== stereo depth vs the 64-beam scan"
$plpp stats --depth "$out/depth.npy" --lidar "$f/velodyne/000000.bin" --calib "$f/calib/000000.txt"
$plpp correct --depth "$out/depth.npy" --lidar "$f/velodyne/000000.bin" --beams 4 \
    --calib "$f/calib/000000.txt" --out "$out/corrected.npy" 2>/dev/null
echo "== after GDC with 4 simulated beams (the beams' own pixels included)"
$plpp stats --depth "$out/corrected.npy" --lidar "$f/velodyne/000000.bin" --calib "$f/calib/000000.txt"
echo "outputs in $out"
