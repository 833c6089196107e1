#!/usr/bin/env bash
# Overload and soak (issue 14). Starts `plpp serve` (tiny model by
# default), measures its capacity (closed loop, 4 clients), then
#  1. OVERLOAD_S s of open-loop load at twice that capacity: every request
#     must be answered (OK within its deadline, or refused explicitly),
#     none lost;
#  2. SOAK_S s at 70% of capacity, sampling the server's RSS, open file
#     descriptors and threads every SAMPLE_S s, with p99 per window and the
#     RSS slope.
# usage: loadtest/soak.sh [BIN]   (env: MODEL, OVERLOAD_S=60, SOAK_S=600,
#        SAMPLE_S=30, DEADLINE_S=10, CALL=estimate, PROTOCOL=grpc)
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/plpp}
MODEL=${MODEL:-models/tiny_random.onnx}
LOADGEN=${LOADGEN:-target/release/examples/loadgen}
OVERLOAD_S=${OVERLOAD_S:-60} SOAK_S=${SOAK_S:-600} SAMPLE_S=${SAMPLE_S:-30}
DEADLINE_S=${DEADLINE_S:-10} CALL=${CALL:-estimate} PROTOCOL=${PROTOCOL:-grpc}
OUT=${OUT:-$(mktemp -d)}
. loadtest/serve-bg.sh
target=$GRPC; [[ $PROTOCOL == rest ]] && target=$HTTP
lg() { RUST_LOG=warn "$LOADGEN" --target "$target" --protocol "$PROTOCOL" --call "$CALL" \
  --deadline-s "$DEADLINE_S" "$@"; }
echo "server: $BIN, model $MODEL, $PROTOCOL $CALL; results in $OUT"
lg --clients 4 --duration-s 20 --warmup 2 --json >"$OUT/capacity.json"
cap=$(python3 -c "import json; print(json.load(open('$OUT/capacity.json'))[0]['ok_per_s'])")
echo "capacity (closed loop, 4 clients, 20 s): $cap req/s"
over=$(python3 -c "print(round(2 * $cap, 2))")
lg --rate "$over" --duration-s "$OVERLOAD_S" --warmup 0 --json >"$OUT/overload.json"
python3 - "$OUT/overload.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))[0]
print(f"overload {r['load']['open']['rate']} req/s for {r['wall_s']:.0f} s: sent {r['sent']}, "
      f"answered {r['answered']}, lost {r['lost']}, late {r['late']}, codes {r['codes']}, "
      f"OK/s {r['ok_per_s']:.2f}, OK p99 {r['ok_latency_s']['p99'] if r['ok_latency_s'] else '-'} s")
PY
soak=$(python3 -c "print(round(0.7 * $cap, 2))")
lg --rate "$soak" --duration-s "$SOAK_S" --warmup 0 --sample-pid "$SERVER_PID" \
  --sample-every-s "$SAMPLE_S" --json >"$OUT/soak.json"
python3 - "$OUT/soak.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))[0]
w = [x for x in r['windows'] if x['answered']]
print(f"soak {r['load']['open']['rate']} req/s for {r['wall_s']:.0f} s: sent {r['sent']}, "
      f"answered {r['answered']}, lost {r['lost']}, late {r['late']}, codes {r['codes']}")
print(f"  RSS {r['windows'][0]['rss_mib']} -> {r['windows'][-1]['rss_mib']} MiB, "
      f"slope {r['rss_slope_mib_per_min']:.3f} MiB/min; open fds {r['windows'][0]['open_fds']} -> "
      f"{r['windows'][-1]['open_fds']}; threads {r['windows'][0]['threads']} -> {r['windows'][-1]['threads']}")
print(f"  OK p99 first window {w[0]['ok_p99_s']:.3f} s, last {w[-1]['ok_p99_s']:.3f} s; "
      f"overall p50 {r['ok_latency_s']['p50']:.3f} p99 {r['ok_latency_s']['p99']:.3f} s")
print("  t_s rss_mib fds threads ok p99_s")
for x in r['windows']:
    print(f"  {x['t_s']:.0f} {x['rss_mib']} {x['open_fds']} {x['threads']} {x['ok']} {x['ok_p99_s']}")
PY
