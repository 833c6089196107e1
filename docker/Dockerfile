# plpp service image (multi-stage). Build from the repository root:
#
#   docker build -f docker/Dockerfile -t plpp .
#   docker run --rm -p 8080:8080 -p 50051:50051 plpp
#
# Not built or run by the project's CI. The development machines have no
# Docker engine and no registry: docker/build-local.sh builds the same
# runtime stage there with podman from docker/Dockerfile.local (the binary
# built outside). Keep it in step with README's set-up commands.

# --- build ---------------------------------------------------------------
FROM rust:1.95-bookworm AS build
RUN apt-get update && apt-get install -y --no-install-recommends python3 python3-pip \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
# protoc comes from the protoc-bin-vendored crate; nothing else is fetched
# by build scripts.
RUN cargo build --release --locked --bin plpp
# ONNX Runtime shared library (CPU) from the onnxruntime wheel on PyPI, and
# OpenVINO's CPU runtime from the openvino wheel (`--backend auto` runs it in
# bf16 on CPUs with AMX or AVX-512 BF16, else ONNX Runtime).
RUN PLPP_CACHE=/opt/plpp-cache scripts/setup-ort.sh \
    && PLPP_CACHE=/opt/plpp-cache scripts/setup-openvino.sh

# --- run -----------------------------------------------------------------
FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates curl \
    && rm -rf /var/lib/apt/lists/* \
    && groupadd --system --gid 10001 plpp \
    && useradd --system --uid 10001 --gid 10001 --no-create-home plpp
COPY --from=build /src/target/release/plpp /usr/local/bin/plpp
COPY --from=build /opt/plpp-cache/ort/libonnxruntime.so.1.32.0 /opt/plpp/lib/libonnxruntime.so.1.32.0
COPY --from=build /opt/plpp-cache/openvino/2026.5.0/ /opt/plpp/lib/openvino/
COPY models/ /opt/plpp/models/
# No compiled-model cache: the root filesystem may be read-only, and
# compiling the model takes under a second.
ENV ORT_DYLIB_PATH=/opt/plpp/lib/libonnxruntime.so.1.32.0 \
    PLPP_OPENVINO_LIB=/opt/plpp/lib/openvino/libopenvino_c.so.2650 \
    PLPP_MODEL_CACHE=none \
    PLPP_MODEL=/opt/plpp/models/psmnet_kitti2015.onnx \
    PLPP_GRPC_ADDR=0.0.0.0:50051 \
    PLPP_HTTP_ADDR=0.0.0.0:8080 \
    PLPP_LOG_JSON=true
# Numeric, so Kubernetes can check runAsNonRoot.
USER 10001:10001
EXPOSE 8080 50051
# /readyz turns 200 after the model is loaded and warmed up (seconds; see
# docs/containers.md).
HEALTHCHECK --interval=10s --timeout=3s --start-period=60s \
    CMD curl -fsS http://127.0.0.1:8080/readyz || exit 1
# plpp drains in-flight requests on SIGTERM (PLPP_SHUTDOWN_GRACE_S, 30 s).
STOPSIGNAL SIGTERM
ENTRYPOINT ["plpp", "serve"]
