#!/usr/bin/env bash
# Memory after bursts (issue 14, defect 5). Starts `plpp serve` with the
# tiny model, sends BURSTS bursts of open-loop load far above capacity
# (REST /v1/correct, then gRPC Estimate, alternately; RATE req/s for
# BURST_S s each), idles IDLE_S s after each, and prints the server's RSS:
# after start, the peak of each burst and after each idle period.
# usage: loadtest/burst.sh [BIN]   (env: BURSTS=4 RATE=60 BURST_S=10 IDLE_S=20)
# Run it once per allocator (binaries built with --features jemalloc or
# --features mimalloc; PLPP_MALLOC_TRIM_MS=0 loadtest/burst.sh for glibc
# untrimmed) or environment (MALLOC_ARENA_MAX=2 loadtest/burst.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/plpp}
MODEL=${MODEL:-models/tiny_random.onnx}
LOADGEN=${LOADGEN:-target/release/examples/loadgen}
BURSTS=${BURSTS:-4} RATE=${RATE:-60} BURST_S=${BURST_S:-10} IDLE_S=${IDLE_S:-20}
OUT=$(mktemp -d)
. loadtest/serve-bg.sh
echo "server: $BIN ${MALLOC_ARENA_MAX:+MALLOC_ARENA_MAX=$MALLOC_ARENA_MAX}"
echo "after start: $(rss_mib) MiB"
for i in $(seq 1 "$BURSTS"); do
  if (( i % 2 )); then args=(--target "$HTTP" --protocol rest --call correct);
  else args=(--target "$GRPC" --protocol grpc --call estimate); fi
  peak=0
  ( while kill -0 $SERVER_PID 2>/dev/null; do rss_mib; echo; sleep 0.5; done ) >"$OUT/rss$i" &
  sampler=$!
  RUST_LOG=warn "$LOADGEN" "${args[@]}" --rate "$RATE" --duration-s "$BURST_S" --warmup 0 \
    --deadline-s 30 --json >"$OUT/burst$i.json"
  kill $sampler; wait $sampler 2>/dev/null || true
  peak=$(sort -n "$OUT/rss$i" | tail -1)
  codes=$(python3 -c "import json,sys; r=json.load(open(sys.argv[1]))[0]; print(r['sent'], 'sent', r['lost'], 'lost', r['codes'])" "$OUT/burst$i.json")
  sleep "$IDLE_S"
  echo "burst $i (${args[3]} ${args[5]}): $codes; peak $peak MiB, after ${IDLE_S} s idle $(rss_mib) MiB"
done
