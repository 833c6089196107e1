# `plpp serve`: gRPC on 50051, REST + /healthz + /readyz + /metrics on 8080.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: plpp
  labels:
    app.kubernetes.io/name: plpp
    app.kubernetes.io/component: server
spec:
  # No `replicas`: the HorizontalPodAutoscaler (hpa.yaml) owns the count, and
  # a fixed number here would reset it on every `kubectl apply`.
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: plpp
      app.kubernetes.io/component: server
  strategy:
    type: RollingUpdate
    rollingUpdate:
      # A new pod needs its model warm-up before it serves: keep every old
      # pod until a new one is Ready.
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: plpp
        app.kubernetes.io/component: server
    spec:
      # SIGTERM -> plpp stops accepting and drains in-flight requests within
      # PLPP_SHUTDOWN_GRACE_S (30 s); with the 5 s preStop pause that is 35 s,
      # under these 45 s, so the kubelet's SIGKILL never cuts a drain short.
      terminationGracePeriodSeconds: 45
      automountServiceAccountToken: false
      # Service links would inject PLPP_HTTP_PORT, PLPP_HTTP_SERVICE_HOST, ...
      # (from the Service plpp-http) into the PLPP_* names plpp reads its
      # settings from.
      enableServiceLinks: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001          # the image's USER (docker/Dockerfile)
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: plpp
              app.kubernetes.io/component: server
      containers:
        - name: plpp
          image: plpp:latest      # set by the overlay (`images:`)
          # A locally loaded image (kind, k3s, a node's own store) must not be
          # pulled; point an overlay's `images:` at a registry and a pinned
          # tag or digest for a real cluster.
          imagePullPolicy: IfNotPresent
          # No command/args: the image's ENTRYPOINT is `plpp serve`.
          envFrom:
            - configMapRef:
                name: plpp-config
          ports:
            - name: http
              containerPort: 8080
              protocol: TCP
            - name: grpc
              containerPort: 50051
              protocol: TCP
          # The model loads (before the ports open) and warms up (/readyz 503)
          # in ~15 s on 2 cores: 60 tries 5 s apart allow 5 min on a slow or
          # busy node before the kubelet restarts the pod. Liveness and
          # readiness start only once this has passed.
          startupProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 60
          # Model loaded and warmed: the pod gets traffic from the Services.
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 3
          # Alive: answered by the HTTP server itself, not by the model, so a
          # long batch does not fail it.
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          lifecycle:
            # plpp closes its listeners at once on SIGTERM and /readyz stays
            # 200 while it drains: wait for the endpoint removal to reach the
            # Services and the clients' DNS first, so no new connection is
            # refused. (`sleep` is in the image's coreutils.)
            preStop:
              exec:
                command: ["sleep", "5"]
          # Memory: the service's RSS peaked at ~3.8 GB in a 400-request burst,
          # measured before admission control existed. Since then the model
          # queue (PLPP_QUEUE_CAPACITY, 32) and the GDC queue
          # (PLPP_GDC_QUEUE_CAPACITY, 16) are bounded and a full queue is
          # refused (429 / RESOURCE_EXHAUSTED) before the body is read; request
          # bodies (PLPP_REQUEST_BUDGET_MB) and unread responses
          # (PLPP_RESPONSE_BUDGET_MB) have budgets of their own, so memory is
          # bounded by those queues, the two budgets and the batch size
          # (docs/service.md, "Memory", has the plan). The request (2Gi) and limit (4Gi) are a
          # starting point that keeps the old peak under the limit: re-size
          # them from the RSS you measure (container_memory_working_set_bytes)
          # under your own load and queue settings.
          # CPU: one model run uses both cores (PLPP_INTRA_OP_THREADS=2);
          # requests = limits gives a predictable model time.
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              cpu: "2"
              memory: 4Gi
          securityContext:
            runAsNonRoot: true
            runAsUser: 10001
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
      volumes:
        # The only writable path (the root filesystem is read-only).
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
