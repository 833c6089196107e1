#!/usr/bin/env bash
# The main job on a fresh machine, on the real KITTI frame committed in
# tests/data/kitti (odometry sequence 05, frame 4; CC BY-NC-SA 3.0, see its
# README): fetch the ONNX Runtime and OpenVINO libraries (cached), build,
# estimate depth with the built-in default model (PSMNet, KITTI 2015
# weights) on the fastest backend this CPU has (--backend auto), correct it
# with 4 LiDAR beams simulated from the 64-beam scan (GDC), print the
# per-range error tables against the other 60 beams (with the frame's own
# sweep, then with its neighbouring sweeps too), and write a picture.
# Usage: scripts/demo.sh [OUTPUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(scripts/setup-ort.sh | tail -n1)}"
PLPP_OPENVINO_LIB="${PLPP_OPENVINO_LIB:-$(scripts/setup-openvino.sh | tail -n1)}"
export ORT_DYLIB_PATH PLPP_OPENVINO_LIB
cargo build --release --locked --bin plpp
out="${1:-$(mktemp -d)}"
mkdir -p "$out/depth"
plpp=target/release/plpp
k=tests/data/kitti
id=050004
# Seconds since $1 (an EPOCHREALTIME).
since() { awk -v a="$1" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.2f", b - a }'; }
echo "== CPU: $(grep -m1 '^model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//'), $(nproc) cores"
t=$EPOCHREALTIME
$plpp estimate --left "$k/image_2/$id.png" --right "$k/image_3/$id.png" \
    --calib "$k/calib/$id.txt" --out "$out/depth/$id.npy"
t_model=$(since "$t")
echo "== median absolute depth error (m) against the 64-beam scan, before and after GDC"
echo "   (4 simulated beams as landmarks; evaluated on the scan's other pixels)"
t=$EPOCHREALTIME
$plpp eval-gdc --kitti "$k" --depth-dir "$out/depth"
t_gdc=$(since "$t")
echo "== the same with the frame's neighbouring sweeps as landmarks too"
echo "   (frames 0-9 of the sequence, 4 beams each, moved in with the car's poses)"
$plpp eval-gdc --kitti "$k" --depth-dir "$out/depth" --sweeps "$k/sequences" --json > "$out/report.json"
t=$EPOCHREALTIME
$plpp eval-gdc --kitti "$k" --depth-dir "$out/depth" --sweeps "$k/sequences"
t_sweeps=$(since "$t")
echo "== the correction's own estimate of its error, without the 64-beam scan (as every"
echo "   service answer carries it): GDC again without the frame's own sweep, scored there"
$plpp correct --depth "$out/depth/$id.npy" --lidar "$k/velodyne/$id.bin" --beams 4 \
    --sequence "$k/sequences/05" --frame 4 --self-check \
    --calib "$k/calib/$id.txt" --out "$out/corrected.npy" 2> /dev/null | grep -v '^corrected depth'
t=$EPOCHREALTIME
$plpp picture --left "$k/image_2/$id.png" --depth "$out/depth/$id.npy" \
    --corrected "$out/corrected.npy" --report "$out/report.json" \
    --lidar "$k/velodyne/$id.bin" --calib "$k/calib/$id.txt" --beams 4 \
    --sequence "$k/sequences/05" --frame 4 --out "$out/demo.png"
t_picture=$(since "$t")
echo "== seconds per stage (each command's wall time, loading included): model $t_model," \
    "GDC + scoring $t_gdc (with sweeps $t_sweeps), picture $t_picture"
echo "outputs in $out (demo.png: left image, depth before and after GDC with their scales in metres,"
echo "  the signed error at the scan's pixels, per-range error bars, bird's-eye views with the 4 beams)"
