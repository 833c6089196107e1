# Relabel a KITTI-layout dataset in shards: an Indexed Job whose pod k
# (JOB_COMPLETION_INDEX, set by Kubernetes for Indexed Jobs) relabels shard k
# of PLPP_SHARD_COUNT, running the model in the pod (no --server).
#
# PLPP_SHARD_COUNT must equal `completions`: change both together (an
# overlay patching one must patch the other), or frames are skipped or done
# twice.
#
# The dataset is the PersistentVolumeClaim `plpp-dataset`, which this base
# does not create: it must hold kitti/ (with kitti/val.txt) and a writable
# out/ folder. The shards run 2 at a time and may land on different nodes,
# so the claim needs ReadWriteMany (or use a node selector and
# ReadWriteOnce). fsGroup makes the volume writable by the image's user on
# volume types that support ownership changes.
#
# A Job's pod template cannot be changed once created: delete the finished
# Job (or let ttlSecondsAfterFinished remove it) before applying it again.
apiVersion: batch/v1
kind: Job
metadata:
  name: plpp-relabel
  labels:
    app.kubernetes.io/name: plpp
    app.kubernetes.io/component: relabel
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 2
  # Retries over all shards; a failed shard's pod is replaced with the same
  # index.
  backoffLimit: 4
  ttlSecondsAfterFinished: 86400
  template:
    metadata:
      labels:
        app.kubernetes.io/name: plpp
        app.kubernetes.io/component: relabel
    spec:
      restartPolicy: Never
      automountServiceAccountToken: false
      enableServiceLinks: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        # A large dataset: change ownership only when the volume's root is
        # not already ours, instead of walking every file at each start.
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: relabel
          image: plpp:latest      # set by the overlay (`images:`)
          imagePullPolicy: IfNotPresent
          # `command` replaces the image's ENTRYPOINT (`plpp serve`).
          command:
            - plpp
            - relabel
            - --kitti
            - /data/kitti
            - --out
            - /data/out
            - --split
            - /data/kitti/val.txt
          envFrom:
            - configMapRef:
                name: plpp-config
          env:
            - name: PLPP_SHARD_COUNT
              value: "4"          # = spec.completions
          # The same model as the server, so the same sizing (deployment.yaml).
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
            - name: dataset
              mountPath: /data
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: dataset
          persistentVolumeClaim:
            claimName: plpp-dataset
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
