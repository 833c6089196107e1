#!/usr/bin/env bash
# Prepare, on a build machine, what the CUDA check (scripts/gpu/cuda-check.sh)
# needs on a GPU machine that cannot fetch anything:
#   - plpp built with `--features cuda` and the load generator (stripped);
#   - ONNX Runtime's CUDA build from the `onnxruntime-gpu` wheel on PyPI
#     (libonnxruntime, its shared-provider and CUDA-provider libraries; CUDA
#     itself, cuDNN and cuBLAS are expected on the GPU machine);
#   - the stereo models to check (MODELS, default the two committed ones:
#     the default 2D-rewritten graph first, the 3D-convolution variant);
# as one xz-compressed tar cut into pieces of at most PART_MB MB, one folder
# each (part-1, part-2, ...), for machines that take files in limited
# transfers; `cat` joins them. So the check needs, besides the stage, only
# the checkout's scripts and its committed frame tests/data/kitti, not
# models/.
#
#   scripts/gpu/stage-cuda.sh STAGE [PART_MB]     (default 50)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
STAGE="${1:?usage: stage-cuda.sh STAGE [PART_MB]}"
PART_MB="${2:-50}"
VERSION="1.32.0"
CACHE="${PLPP_CACHE:-$HOME/.cache/plpp}"
PY="${PYTHON:-python3}"
read -r -a models <<<"${MODELS:-models/psmnet_kitti2015.onnx models/psmnet_kitti2015_conv3d.onnx}"

mkdir -p "$CACHE/wheels"
wheel="$(find "$CACHE/wheels" -name "onnxruntime_gpu-$VERSION-*.whl" | head -n1)"
if [ -z "$wheel" ]; then
    echo "downloading the onnxruntime-gpu==$VERSION wheel into $CACHE/wheels" >&2
    "$PY" -m pip download --disable-pip-version-check --no-deps --only-binary=:all: \
        --progress-bar off -d "$CACHE/wheels" "onnxruntime-gpu==$VERSION" >&2
    wheel="$(find "$CACHE/wheels" -name "onnxruntime_gpu-$VERSION-*.whl" | head -n1)"
fi

(cd "$ROOT" && cargo build --release --locked --features cuda --bin plpp --example loadgen >&2)

rm -rf "$STAGE"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
mkdir -p "$work/plpp-cuda/bin" "$work/plpp-cuda/lib" "$work/plpp-cuda/models"
for m in "${models[@]}"; do
    cp "$ROOT/$m" "$work/plpp-cuda/models/"
    basename "$m" >> "$work/plpp-cuda/models/ORDER"
done
"$PY" - "$wheel" "$work/plpp-cuda/lib" "$VERSION" <<'PYEOF'
import shutil, sys, zipfile
wheel, dest, version = sys.argv[1:]
want = [f"libonnxruntime.so.{version}", "libonnxruntime_providers_shared.so",
        "libonnxruntime_providers_cuda.so"]
with zipfile.ZipFile(wheel) as z:
    names = {n.rsplit("/", 1)[-1]: n for n in z.namelist() if n.startswith("onnxruntime/capi/")}
    missing = [w for w in want if w not in names]
    if missing:
        sys.exit(f"{wheel} lacks {missing}; it has {sorted(names)}")
    for w in want:
        with z.open(names[w]) as src, open(f"{dest}/{w}", "wb") as out:
            shutil.copyfileobj(src, out)
PYEOF
strip -o "$work/plpp-cuda/bin/plpp" "$ROOT/target/release/plpp"
strip -o "$work/plpp-cuda/bin/loadgen" "$ROOT/target/release/examples/loadgen"
(cd "$work/plpp-cuda" && sha256sum bin/* lib/* models/* > SHA256SUMS)
echo "compressing $(du -sh "$work/plpp-cuda" | cut -f1)" >&2
tar -C "$work" -cf - plpp-cuda | xz -T0 -6 > "$work/plpp-cuda.tar.xz"
mkdir -p "$STAGE"
split -b "$((PART_MB * 1000000))" -d "$work/plpp-cuda.tar.xz" "$work/piece."
n=0
for p in "$work"/piece.*; do
    n=$((n + 1))
    mkdir -p "$STAGE/part-$n"
    mv "$p" "$STAGE/part-$n/plpp-cuda.tar.xz.${p##*.}"
done
(cd "$work" && sha256sum plpp-cuda.tar.xz) > "$STAGE/part-$n/plpp-cuda.tar.xz.sha256"
du -b "$STAGE"/part-* | sed 's/^/staged /' >&2
echo "$STAGE: $n parts"
