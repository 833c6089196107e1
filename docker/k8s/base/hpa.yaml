# Scale on CPU: a model run keeps both cores of a pod busy, so CPU
# utilisation of the request (2 CPU) follows the model's busy fraction.
# Queue depth (plpp_queue_depth) would be the better signal; it needs a
# custom-metrics adapter, which this base does not assume.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: plpp
  labels:
    app.kubernetes.io/name: plpp
    app.kubernetes.io/component: server
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: plpp
  minReplicas: 2
  maxReplicas: 6
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    # A new pod serves only after its warm-up: scale up promptly, and down
    # slowly so a burst does not pay the warm-up twice.
    scaleUp:
      stabilizationWindowSeconds: 0
      policies:
        - type: Pods
          value: 2
          periodSeconds: 60
    scaleDown:
      stabilizationWindowSeconds: 300
      policies:
        - type: Pods
          value: 1
          periodSeconds: 120
