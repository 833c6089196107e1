# The relabel shards run the model in the pod too: one GPU each.
apiVersion: batch/v1
kind: Job
metadata:
  name: plpp-relabel
spec:
  template:
    spec:
      tolerations:
        - key: nvidia.com/gpu
          operator: Exists
          effect: NoSchedule
      containers:
        - name: relabel
          resources:
            limits:
              nvidia.com/gpu: 1
