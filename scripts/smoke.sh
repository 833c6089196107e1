#!/usr/bin/env bash
# Smoke test of a RUNNING plpp server (it starts nothing itself): sends one
# KITTI frame with curl (REST, multipart) and with grpcurl (gRPC, through
# server reflection: no proto file needed) and prints the statistics.
#
#   plpp serve &                      # or: cargo run --release -- serve
#   scripts/smoke.sh [FRAME_ID]       # default 000000
#
# Environment: PLPP_HTTP (default 127.0.0.1:8080), PLPP_GRPC (127.0.0.1:50051),
# PLPP_KITTI (default ../shared/kitti). grpcurl is optional: without it the
# gRPC half is skipped with a message (install: go install
# github.com/fullstorydev/grpcurl/cmd/grpcurl@latest, or a release binary).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
HTTP="${PLPP_HTTP:-127.0.0.1:8080}"
GRPC="${PLPP_GRPC:-127.0.0.1:50051}"
KITTI="${PLPP_KITTI:-$ROOT/../shared/kitti}/odometry"
ID="${1:-000000}"
for f in "image_2/$ID.png" "image_3/$ID.png" "calib/$ID.txt" "velodyne/$ID.bin"; do
    [ -f "$KITTI/$f" ] || { echo "missing $KITTI/$f (set PLPP_KITTI)" >&2; exit 1; }
done

echo "== REST: readiness and model"
curl -fsS "http://$HTTP/readyz"
curl -fsS "http://$HTTP/v1/model"; echo

echo "== REST: POST /v1/estimate (4-beam LiDAR, GDC on, full scan as ground truth)"
curl -fsS "http://$HTTP/v1/estimate" \
    -F left=@"$KITTI/image_2/$ID.png" -F right=@"$KITTI/image_3/$ID.png" \
    -F calib=@"$KITTI/calib/$ID.txt" -F lidar=@"$KITTI/velodyne/$ID.bin" \
    -F ground_truth=@"$KITTI/velodyne/$ID.bin" \
    -F 'options={"simulate_beams": 4, "outputs": {"depth": false, "corrected_depth": false}}' \
    -o /tmp/plpp-smoke.json
python3 - /tmp/plpp-smoke.json <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print("request", r["request_id"], "model", r["model_name"], r["model_version"])
print("timings (ms):", {k: round(v, 1) for k, v in r["timings"].items()})
for w in r["warnings"]:
    print("warning:", w)
for name, t in r["stats"].items():
    print(f"{name}: median abs error per 10 m bin (m):",
          " ".join("-" if b["median"] is None else f"{b['median']:.3f}" for b in t["bins"]),
          f"| all {t['all']['median']:.3f} (n={t['all']['count']})")
PY

echo "== gRPC (grpcurl, reflection)"
if ! command -v grpcurl >/dev/null; then
    echo "grpcurl not installed: gRPC half skipped"
    exit 0
fi
grpcurl -plaintext "$GRPC" grpc.health.v1.Health/Check
grpcurl -plaintext "$GRPC" list plpp.v1.Plpp
python3 - "$KITTI" "$ID" > /tmp/plpp-smoke-req.json <<'PY'
import base64, json, sys
k, i = sys.argv[1], sys.argv[2]
rd = lambda p: base64.b64encode(open(f"{k}/{p}", "rb").read()).decode()
print(json.dumps({
    "request_id": "smoke-grpc",
    "left": {"encoded": rd(f"image_2/{i}.png")}, "right": {"encoded": rd(f"image_3/{i}.png")},
    "calib": {"kitti_text": open(f"{k}/calib/{i}.txt").read()},
    "lidar": {"points": rd(f"velodyne/{i}.bin")},
    "options": {"simulate_beams": 4, "outputs": {"depth": False, "corrected_depth": False}},
}))
PY
grpcurl -plaintext -max-msg-sz 67108864 -d @ "$GRPC" plpp.v1.Plpp/Estimate < /tmp/plpp-smoke-req.json \
    | python3 -c 'import json,sys; r=json.load(sys.stdin); print("gRPC", r["requestId"], r["timings"]); [print(k, [round(b.get("median", float("nan")), 3) for b in v["bins"]]) for k, v in r["stats"].items()]'
