# REST (/v1/estimate, /v1/correct, /v1/model, /openapi.json), /healthz,
# /readyz and /metrics on 8080: a plain ClusterIP Service (HTTP/1.1
# connections are short enough for connection balancing).
apiVersion: v1
kind: Service
metadata:
  name: plpp-http
  labels:
    app.kubernetes.io/name: plpp
    app.kubernetes.io/component: server
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: plpp
    app.kubernetes.io/component: server
  ports:
    - name: http
      port: 8080
      targetPort: http
      protocol: TCP
      appProtocol: http
