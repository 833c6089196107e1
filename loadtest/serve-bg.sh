# Sourced by burst.sh and soak.sh: starts `plpp serve` in the background on
# loopback ports and waits for /readyz. Sets SERVER_PID, HTTP, GRPC.
# Needs: BIN (the plpp binary), MODEL; extra flags in SERVE_FLAGS.
HTTP=127.0.0.1:${HTTP_PORT:-18080}
GRPC=127.0.0.1:${GRPC_PORT:-15051}
"$BIN" serve --model "$MODEL" --http-addr "$HTTP" --grpc-addr "$GRPC" ${SERVE_FLAGS:-} \
  >"$OUT/server.log" 2>&1 &
SERVER_PID=$!
trap 'kill $SERVER_PID 2>/dev/null; wait $SERVER_PID 2>/dev/null' EXIT
for _ in $(seq 1 600); do
  curl -sf "http://$HTTP/readyz" >/dev/null && break
  kill -0 $SERVER_PID 2>/dev/null || { cat "$OUT/server.log"; exit 1; }
  sleep 0.1
done
rss_mib() { awk '/^VmRSS:/ { printf "%.1f", $2 / 1024 }' "/proc/$SERVER_PID/status"; }
