#!/usr/bin/env bash
# The whole test suite on a fresh machine: fetch the ONNX Runtime and
# OpenVINO libraries (cached in ${PLPP_CACHE:-~/.cache/plpp}), lint the
# deployment files, check the alert rules, then every Rust test, then the
# Python client's tests against live servers. Tests that need ../shared/kitti (or PLPP_KITTI) say SKIPPED
# when it is absent, and fail instead under CI=true.
set -euo pipefail
cd "$(dirname "$0")/.."
ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(scripts/setup-ort.sh | tail -n1)}"
PLPP_OPENVINO_LIB="${PLPP_OPENVINO_LIB:-$(scripts/setup-openvino.sh | tail -n1)}"
export ORT_DYLIB_PATH PLPP_OPENVINO_LIB
# The deployment files (Dockerfiles, compose, Kubernetes), offline.
scripts/lint-deploy.sh
# The alert rules and the dashboard (promtool from Debian's prometheus package).
scripts/check-monitoring.sh
# The release profile, the demo's: the dependencies the demo built are
# reused where the dev-dependencies leave their features unchanged
# (docs/measurements.md#fresh-machine). Debug assertions are off in it;
# `cargo test` (the dev profile) runs them.
cargo test --release --locked
# The Python client (clients/python) against `plpp serve` on the tiny model.
scripts/test-python.sh
