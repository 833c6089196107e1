# gRPC (plpp.v1.Plpp, grpc.health.v1, reflection) on 50051: a headless
# Service, so its DNS name resolves to every ready pod's address.
#
# A ClusterIP Service balances connections, not requests: gRPC keeps one
# long-lived HTTP/2 connection and multiplexes every call on it, so behind a
# ClusterIP all of a client's calls land on one pod. Clients balance
# themselves over the headless DNS names instead:
#   - `plpp relabel --server` with several addresses, round-robin over them;
#   - a gRPC client with DNS resolution and the round_robin policy, e.g.
#     target dns:///plpp-grpc.NAMESPACE.svc.cluster.local:50051 and
#     loadBalancingConfig [{"round_robin": {}}] (grpc-go, grpc-java, ...);
#   - or a mesh / L7 proxy that speaks HTTP/2 (nginx grpc_pass, Envoy).
apiVersion: v1
kind: Service
metadata:
  name: plpp-grpc
  labels:
    app.kubernetes.io/name: plpp
    app.kubernetes.io/component: server
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: plpp
    app.kubernetes.io/component: server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: kubernetes.io/h2c
