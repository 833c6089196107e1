# The server: one GPU a pod; tolerate the usual taint of GPU node pools.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: plpp
spec:
  template:
    spec:
      tolerations:
        - key: nvidia.com/gpu
          operator: Exists
          effect: NoSchedule
      containers:
        - name: plpp
          resources:
            limits:
              nvidia.com/gpu: 1
