# plpp on Kubernetes: the namespace-free base. Apply an overlay, not this:
#
#   kubectl apply -k docker/k8s/overlays/cpu -n NAMESPACE    # plpp:latest (the default)
#   kubectl apply -k docker/k8s/overlays/gpu -n NAMESPACE    # plpp:cuda, one NVIDIA GPU a pod
#
# Every object carries app.kubernetes.io/name: plpp (`labels:` below, for
# the generated ConfigMap too). Selectors and pod templates spell it out in
# each file, with app.kubernetes.io/component (server | relabel), so the
# Services and the PDB never select the relabel Job's pods.
# Checked offline by scripts/lint-deploy.sh (kustomize + the Kubernetes
# 1.30 schemas, strict); never applied to a cluster by the project.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - deployment.yaml
  - service-grpc.yaml
  - service-http.yaml
  - hpa.yaml
  - pdb.yaml
  - relabel-job.yaml
labels:
  - pairs:
      app.kubernetes.io/name: plpp
    includeSelectors: false
# Settings of `plpp serve` and `plpp relabel` (every flag is also a PLPP_*
# variable: docs/service.md, "Configuration"). The generated name carries a
# hash of the contents, so changing a value rolls the Deployment.
configMapGenerator:
  - name: plpp-config
    literals:
      # The image sets both already; kept here so any image listens on the
      # pod's address and the probes and Services find it.
      - PLPP_GRPC_ADDR=0.0.0.0:50051
      - PLPP_HTTP_ADDR=0.0.0.0:8080
      - PLPP_LOG_JSON=true
      # ONNX Runtime's default thread count is the node's cores, not the
      # container's CPU limit: pin both pools to the 2 CPUs of the limit
      # (deployment.yaml), or a 64-core node runs 64 threads throttled to 2.
      - PLPP_INTRA_OP_THREADS=2
      - PLPP_GDC_WORKERS=2
      # Admission control (docs/service.md, "Limits"): the bounded model and
      # GDC queues are what keep memory within the limit below.
      - PLPP_QUEUE_CAPACITY=32
      - PLPP_GDC_QUEUE_CAPACITY=16
      - PLPP_MAX_BATCH_SIZE=4
      # Below terminationGracePeriodSeconds (45) minus the preStop pause (5).
      - PLPP_SHUTDOWN_GRACE_S=30
      # Connections (docs/service.md, "Limits" and "Reliability"): idle ones
      # go away after 20 s and any after 30 min (GOAWAY, 60 s for requests
      # in flight), so gRPC clients of the headless Service spread over new
      # replicas after a scale-up; a response not read for 30 s is given up.
      - PLPP_IDLE_TIMEOUT_S=20
      - PLPP_MAX_CONNECTION_AGE_S=1800
      - PLPP_MAX_CONNECTION_AGE_GRACE_S=60
      - PLPP_WRITE_TIMEOUT_S=30
      # Responses waiting for slow clients, at most (with the bounded queues,
      # what keeps 1,024 slow readers within the 4Gi limit).
      - PLPP_RESPONSE_BUDGET_MB=512
      # Request bodies read and not yet decoded, at most: with the response
      # budget, the bounded queues and the model, what keeps a burst of
      # large uploads within the 4Gi limit (docs/service.md, "Memory").
      - PLPP_REQUEST_BUDGET_MB=256
      # Off: behind the Services and any mesh or ingress, many clients can
      # share one source address. Set it where clients connect directly.
      - PLPP_MAX_CONNECTIONS_PER_PEER=0
      # The accept queue: it must hold the connections that arrive while the
      # server makes room at the limit (a dropped SYN is retried after 1 s).
      # The kernel caps it at the pod's net.core.somaxconn (4096 on current
      # kernels; the server logs a warning when it is lower).
      - PLPP_LISTEN_BACKLOG=4096
