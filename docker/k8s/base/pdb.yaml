# Voluntary disruptions (node drains, upgrades) keep at least one ready
# server.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: plpp
  labels:
    app.kubernetes.io/name: plpp
    app.kubernetes.io/component: server
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: plpp
      app.kubernetes.io/component: server
