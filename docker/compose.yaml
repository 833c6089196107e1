# Two plpp replicas behind nginx, on one host:
#
#   docker compose -f docker/compose.yaml up -d          # lb on :8080 (REST) and :50051 (gRPC)
#   docker compose -f docker/compose.yaml --profile relabel run --rm relabel
#
# Needs the image plpp:latest (docker/Dockerfile, built from the repository
# root); the lb image plpp-nginx:local is built from docker/nginx/. Only the
# lb publishes ports; the replicas are reached on the compose network.
# Checked offline by scripts/lint-deploy.sh (`docker-compose config -q`);
# run on the development machines (no Docker engine) with podman-compose by
# docker/compose-local.sh, which also relabels frames through the lb.
name: plpp

x-plpp-server: &plpp-server
  image: plpp:latest
  # The image's ENTRYPOINT is `plpp serve`; it listens on 0.0.0.0:8080 and
  # 0.0.0.0:50051 (PLPP_HTTP_ADDR, PLPP_GRPC_ADDR set in the image).
  read_only: true
  tmpfs:
    - /tmp
  cap_drop:
    - ALL
  security_opt:
    - no-new-privileges:true
  expose:
    - "8080"
    - "50051"
  healthcheck:
    # 200 once the model is loaded and warmed up (~15 s on 2 cores).
    test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8080/readyz"]
    interval: 10s
    timeout: 3s
    retries: 3
    start_period: 120s
  # plpp drains in-flight requests for up to PLPP_SHUTDOWN_GRACE_S (30 s)
  # after SIGTERM; the default 10 s would SIGKILL it mid-drain. (podman:
  # podman-compose 1.6 passes it to `podman stop -t`; a plain `podman stop`
  # needs --time 35, or the container --stop-timeout 35.)
  stop_signal: SIGTERM
  stop_grace_period: 35s
  restart: unless-stopped

services:
  plpp-1:
    <<: *plpp-server
  plpp-2:
    <<: *plpp-server

  # nginx: REST on 8080 (HTTP/1.1 to either replica), gRPC on 50051 (HTTP/2,
  # grpc_pass, balanced per call, not per connection). docker/nginx/nginx.conf.
  lb:
    image: plpp-nginx:local
    build:
      context: nginx
      dockerfile: Dockerfile
    read_only: true
    tmpfs:
      - /tmp
    cap_drop:
      - ALL
    security_opt:
      - no-new-privileges:true
    # PLPP_LB_HTTP / PLPP_LB_GRPC: [HOST_IP:]PORT on the host (defaults 8080,
    # 50051; docker/compose-local.sh uses 127.0.0.1:18180 and :18151).
    ports:
      - "${PLPP_LB_HTTP:-8080}:8080"
      - "${PLPP_LB_GRPC:-50051}:50051"
    # nginx resolves plpp-1 and plpp-2 when it starts: they must exist. Not
    # `service_healthy`: nginx stops sending to a replica that fails (passive
    # checks), and a wait on health checks never ends where the engine runs
    # no health checks (podman without systemd).
    depends_on:
      plpp-1:
        condition: service_started
      plpp-2:
        condition: service_started
    # nginx finishes in-flight requests on SIGQUIT (graceful stop).
    stop_signal: SIGQUIT
    stop_grace_period: 35s
    restart: unless-stopped

  # Prometheus scraping both replicas' /metrics, with the alert rules of
  # docker/monitoring/ (`--profile monitoring` only). Its UI and HTTP API on
  # PLPP_PROM_HTTP ([HOST_IP:]PORT, default 9090; docker/compose-local.sh
  # --monitoring uses 127.0.0.1:18190). The series live in the /tmp tmpfs:
  # as long as the container.
  prometheus:
    image: plpp-prometheus:local
    profiles:
      - monitoring
    build:
      context: monitoring
      dockerfile: Dockerfile
    read_only: true
    tmpfs:
      - /tmp
    cap_drop:
      - ALL
    security_opt:
      - no-new-privileges:true
    ports:
      - "${PLPP_PROM_HTTP:-9090}:9090"
    depends_on:
      plpp-1:
        condition: service_started
      plpp-2:
        condition: service_started
    restart: unless-stopped

  # Relabel a KITTI-layout folder through the lb (gRPC, balanced over both
  # replicas): `--profile relabel` only. The output folder on the host must be
  # writable by uid 10001 (the image's user).
  relabel:
    image: plpp:latest
    profiles:
      - relabel
    # Replaces the image's ENTRYPOINT (`plpp serve`).
    entrypoint:
      - plpp
      - relabel
      - --kitti
      - /data/kitti
      - --out
      - /data/out
      - --server
      - lb:50051
    read_only: true
    tmpfs:
      - /tmp
    cap_drop:
      - ALL
    security_opt:
      - no-new-privileges:true
    volumes:
      # Paths relative to this file (docker/): by default the project's
      # shared KITTI copy beside the checkout, and docker/relabel-out/.
      - type: bind
        source: ${PLPP_KITTI:-../../shared/kitti/odometry}
        target: /data/kitti
        read_only: true
      - type: bind
        source: ${PLPP_RELABEL_OUT:-./relabel-out}
        target: /data/out
        bind:
          create_host_path: true
    depends_on:
      lb:
        condition: service_started
    restart: "no"
