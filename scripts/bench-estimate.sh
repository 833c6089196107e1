#!/usr/bin/env bash
# `plpp estimate` per frame, backends alternating run by run in one
# invocation: the model time (the `seconds` of the "estimated" log line:
# padding, the model run, cropping) and the whole process's wall time
# (library load, model load/compile, image read, model run, .npy write).
#
#   scripts/bench-estimate.sh [ROUNDS] [FRAME_DIR] [ID] [BACKENDS...]
#   scripts/bench-estimate.sh 5 ../shared/kitti/odometry 000000 ort openvino
#
# Defaults: 5 rounds, the committed frame tests/data/kitti/050004, ort and
# openvino. Prints every run, then per backend the median and range.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
rounds="${1:-5}"
k="${2:-tests/data/kitti}"
id="${3:-050004}"
shift $(( $# < 3 ? $# : 3 ))
backends=("$@")
[ ${#backends[@]} -gt 0 ] || backends=(ort openvino)
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(scripts/setup-ort.sh | tail -1)}"
export PLPP_OPENVINO_LIB="${PLPP_OPENVINO_LIB:-$(scripts/setup-openvino.sh | tail -1)}"
cargo build --release --locked --bin plpp >&2
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
for r in $(seq "$rounds"); do
    for b in "${backends[@]}"; do
        t0=$(date +%s.%N)
        RUST_LOG=info target/release/plpp estimate --backend "$b" \
            --left "$k/image_2/$id.png" --right "$k/image_3/$id.png" \
            --calib "$k/calib/$id.txt" --out "$tmp/d.npy" 2> "$tmp/log"
        t1=$(date +%s.%N)
        model=$(grep -o 'seconds=[0-9.]*' "$tmp/log" | tail -1 | cut -d= -f2)
        [ -n "$model" ] || { cat "$tmp/log" >&2; echo "no model time in the log" >&2; exit 1; }
        wall=$(awk -v a="$t0" -v b="$t1" 'BEGIN { print b - a }')
        printf '%s round %d: model %.3f s, process %.3f s\n' "$b" "$r" "$model" "$wall"
        echo "$b $model $wall" >> "$tmp/all"
    done
done
echo "frame $k/$id, $rounds rounds"
for b in "${backends[@]}"; do
    awk -v b="$b" '$1 == b { m[++n] = $2; w[n] = $3 }
        function med(a, n,   i, j, t) { for (i = 1; i <= n; i++) for (j = i + 1; j <= n; j++) if (a[j] < a[i]) { t = a[i]; a[i] = a[j]; a[j] = t }
            return n % 2 ? a[(n + 1) / 2] : (a[n / 2] + a[n / 2 + 1]) / 2 }
        END { lo = hi = m[1]; for (i = 1; i <= n; i++) { if (m[i] < lo) lo = m[i]; if (m[i] > hi) hi = m[i] }
              wlo = whi = w[1]; for (i = 1; i <= n; i++) { if (w[i] < wlo) wlo = w[i]; if (w[i] > whi) whi = w[i] }
              printf "%s: model median %.3f s (%.3f-%.3f), process median %.3f s (%.3f-%.3f)\n", b, med(m, n), lo, hi, med(w, n), wlo, whi }' "$tmp/all"
done
