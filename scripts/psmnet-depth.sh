#!/usr/bin/env bash
# PSMNet depth maps for every frame of a KITTI odometry-layout folder, the
# stereo input of `plpp eval-gdc --cv-by-sequence`:
#
#   scripts/psmnet-depth.sh OUT [KITTI_DIR] [REFERENCE_DIR]
#
# Frames with a map in REFERENCE_DIR (default ../shared/reference/psmnet_depth)
# take it as it is (the reference protocol's own maps); the others are made
# with the default model on ONNX Runtime fp32 (`plpp estimate --backend
# ort`), the runtime the reference maps were made with. Idempotent: maps
# already in OUT are kept. Needs a release build (`cargo build --release`).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:?usage: scripts/psmnet-depth.sh OUT [KITTI_DIR] [REFERENCE_DIR]}
KITTI=${2:-../shared/kitti/odometry}
REF=${3:-../shared/reference/psmnet_depth}
PLPP=${PLPP:-target/release/plpp}
[ -x "$PLPP" ] || { echo "psmnet-depth: build first: cargo build --release" >&2; exit 1; }
ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(scripts/setup-ort.sh | tail -n1)}"
export ORT_DYLIB_PATH
mkdir -p "$OUT"
made=0 copied=0 kept=0
for img in "$KITTI"/image_2/*.png; do
    id=$(basename "$img" .png)
    if [ -s "$OUT/$id.npy" ]; then
        kept=$((kept + 1))
    elif [ -s "$REF/$id.npy" ]; then
        cp "$REF/$id.npy" "$OUT/$id.npy"
        copied=$((copied + 1))
    else
        "$PLPP" estimate --backend ort --left "$img" --right "$KITTI/image_3/$id.png" \
            --calib "$KITTI/calib/$id.txt" --out "$OUT/$id.tmp.npy"
        mv "$OUT/$id.tmp.npy" "$OUT/$id.npy"
        made=$((made + 1))
    fi
done
echo "psmnet-depth: $OUT: $copied from $REF, $made estimated, $kept kept" >&2
