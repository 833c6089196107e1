#!/usr/bin/env bash
# The CUDA path end to end on a GPU machine (run from the checkout's root),
# from a stage written by scripts/gpu/stage-cuda.sh:
#   1. for each staged model: `plpp estimate` on the committed frame
#      tests/data/kitti/050004 with ONNX Runtime's CUDA execution provider
#      (3 runs: the first includes cuDNN's algorithm search) and with the
#      CPU provider; the two depth maps compared pixel by pixel;
#   2. `plpp serve` on CUDA with the first staged model (the default) at
#      --max-batch-size 1, 2, 4, 8, each driven by the load generator with
#      twice as many clients as the batch holds (gRPC Estimate, stereo +
#      4-beam GDC): throughput, p50/p99.
# Everything goes to OUT (summary.txt, the logs, loadgen JSON).
#
#   scripts/gpu/cuda-check.sh STAGE OUT
# CUDA, cuDNN and cuBLAS are taken from the Python environment's nvidia-*
# packages when present (PyTorch's), else from the system.
# PROVIDER=cpu BATCHES="1" REQUESTS=1 runs the same steps without a GPU (a
# dry run of the script itself).
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.." || exit 1
STAGE="${1:?usage: cuda-check.sh STAGE OUT}"
OUT="${2:?usage: cuda-check.sh STAGE OUT}"
PROVIDER="${PROVIDER:-cuda}"
BATCHES="${BATCHES:-1 2 4 8}"
REQUESTS="${REQUESTS:-16}"   # requests per batch slot
PY="${PYTHON:-python3}"
mkdir -p "$OUT"
SUM="$OUT/summary.txt"
say() { echo "$*" | tee -a "$SUM"; }

# Join the pieces in their numeric order, whatever part they are in.
pieces=$(find "$STAGE" -name 'plpp-cuda.tar.xz.[0-9]*' | awk -F. '{ print $NF " " $0 }' | sort -n | cut -d' ' -f2)
[ -n "$pieces" ] || { say "no pieces under $STAGE"; exit 1; }
work="$(mktemp -d)"
# shellcheck disable=SC2086
cat $pieces > "$work/plpp-cuda.tar.xz"
want=$(cut -d' ' -f1 "$(find "$STAGE" -name plpp-cuda.tar.xz.sha256 | head -n1)")
have=$(sha256sum "$work/plpp-cuda.tar.xz" | cut -d' ' -f1)
[ "$want" = "$have" ] || { say "joined archive sha256 $have, expected $want: a piece is missing"; exit 1; }
tar -C "$work" -xJf "$work/plpp-cuda.tar.xz" || exit 1
D="$work/plpp-cuda"
(cd "$D" && sha256sum -c --quiet SHA256SUMS) || { say "unpacked files differ from SHA256SUMS"; exit 1; }

nv=$("$PY" - <<'PYEOF' 2>/dev/null
import glob, os, site
dirs = set()
for sp in site.getsitepackages():
    for f in glob.glob(os.path.join(sp, "nvidia", "**", "lib*.so*"), recursive=True):
        dirs.add(os.path.dirname(f))
print(":".join(sorted(dirs)))
PYEOF
)
export LD_LIBRARY_PATH="$D/lib${nv:+:$nv}${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
export ORT_DYLIB_PATH="$D/lib/libonnxruntime.so.1.32.0"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>&1 | sed 's/^/gpu: /' | tee -a "$SUM"

k=tests/data/kitti; id=050004
estimate() {  # model, provider, out file, log file
    RUST_LOG=info "$D/bin/plpp" estimate --backend ort --execution-provider "$2" \
        --left "$k/image_2/$id.png" --right "$k/image_3/$id.png" --calib "$k/calib/$id.txt" \
        --model "$1" --out "$3" >"$4" 2>&1
}
model_s() { grep -o 'seconds=[0-9.]*' "$1" | tail -1 | cut -d= -f2; }
mapfile -t models < "$D/models/ORDER"
for name in "${models[@]}"; do
    MODEL="$D/models/$name"; tag="${name%.onnx}"
    say "model: $name ($(sha256sum "$MODEL" | cut -c1-12))"
    for r in 1 2 3; do
        t0=$(date +%s.%N)
        if ! estimate "$MODEL" "$PROVIDER" "$OUT/${tag}_$PROVIDER.npy" "$OUT/${tag}_${PROVIDER}_$r.log"; then
            say "estimate on $PROVIDER failed:"; tail -n 20 "$OUT/${tag}_${PROVIDER}_$r.log" | tee -a "$SUM"; exit 1
        fi
        t1=$(date +%s.%N)
        say "  estimate $PROVIDER run $r: model $(model_s "$OUT/${tag}_${PROVIDER}_$r.log") s, process $(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.2f", b - a }') s"
    done
    t0=$(date +%s.%N)
    estimate "$MODEL" cpu "$OUT/${tag}_cpu.npy" "$OUT/${tag}_cpu.log" || { say "estimate on CPU failed"; tail -n 20 "$OUT/${tag}_cpu.log" | tee -a "$SUM"; continue; }
    t1=$(date +%s.%N)
    say "  estimate cpu ($(nproc) cores): model $(model_s "$OUT/${tag}_cpu.log") s, process $(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.2f", b - a }') s"
    "$PY" - "$OUT/${tag}_$PROVIDER.npy" "$OUT/${tag}_cpu.npy" "$PROVIDER" <<'PYEOF' | tee -a "$SUM"
import sys
import numpy as np
a, b = np.load(sys.argv[1]).astype(np.float64), np.load(sys.argv[2]).astype(np.float64)
m = (b > 0) & np.isfinite(a) & np.isfinite(b)
r = np.abs(a[m] - b[m]) / b[m]
print(f"  depth {sys.argv[3]} vs cpu: {m.sum()} px, relative difference median {np.median(r):.2e}, "
      f"p99 {np.percentile(r, 99):.2e}, max {r.max():.2e}")
PYEOF
done

MODEL="$D/models/${models[0]}"
for bs in $BATCHES; do
    http=127.0.0.1:$((18080 + bs)); grpc=127.0.0.1:$((15050 + bs))
    "$D/bin/plpp" serve --model "$MODEL" --backend ort --execution-provider "$PROVIDER" \
        --max-batch-size "$bs" --http-addr "$http" --grpc-addr "$grpc" >"$OUT/serve_b$bs.log" 2>&1 &
    pid=$!
    ready=0
    for _ in $(seq 1 1200); do
        if "$PY" -c "import urllib.request,sys; urllib.request.urlopen('http://$http/readyz', timeout=1)" 2>/dev/null; then ready=1; break; fi
        kill -0 $pid 2>/dev/null || break
        sleep 0.1
    done
    if [ $ready = 1 ]; then
        "$D/bin/loadgen" --target "$grpc" --protocol grpc --kitti "$k" --clients $((2 * bs)) \
            --requests $((REQUESTS * bs)) --json >"$OUT/loadgen_b$bs.json" 2>"$OUT/loadgen_b$bs.log"
        "$PY" - "$OUT/loadgen_b$bs.json" "$bs" "$PROVIDER" <<'PYEOF' | tee -a "$SUM"
import json, sys
for r in json.load(open(sys.argv[1])):
    lat = r.get("ok_latency_s") or {}
    print(f"serve {sys.argv[3]} batch {sys.argv[2]}: load {r['load']}, sent {r['sent']}, lost {r['lost']}, "
          f"codes {r['codes']}, {r['ok_per_s']:.2f} OK/s, p50 {lat.get('p50', float('nan')):.3f} s, "
          f"p99 {lat.get('p99', float('nan')):.3f} s")
PYEOF
    else
        say "serve $PROVIDER batch $bs: not ready"; tail -n 20 "$OUT/serve_b$bs.log" | tee -a "$SUM"
    fi
    kill -TERM $pid 2>/dev/null; wait $pid 2>/dev/null
done
say "done"
