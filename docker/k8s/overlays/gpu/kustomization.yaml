# One NVIDIA GPU a pod for the stereo model: image plpp:cuda and ONNX
# Runtime's CUDA execution provider (--execution-provider cuda,
# PLPP_EXECUTION_PROVIDER; src/stereo/select.rs). GDC stays on the CPUs.
#
#   kubectl apply -k docker/k8s/overlays/gpu -n NAMESPACE
#
# plpp:cuda is not built by docker/Dockerfile: it needs plpp built with
# `--features cuda` and an ONNX Runtime library built with CUDA (the
# onnxruntime-gpu wheel) plus the CUDA/cuDNN runtime it links against. The
# nodes need the NVIDIA device plugin (it advertises nvidia.com/gpu).
#
# Not measured: the memory figures of the base are from the CPU backend
# (CUDA adds its own host memory), and the base's CPU-utilisation HPA sees
# little of a GPU pod's load; re-size both from measurements, and keep
# maxReplicas within the GPUs you have.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
images:
  - name: plpp
    newName: plpp
    newTag: cuda
configMapGenerator:
  - name: plpp-config
    behavior: merge
    literals:
      - PLPP_EXECUTION_PROVIDER=cuda
patches:
  - path: gpu-deployment.yaml
  - path: gpu-relabel-job.yaml
