# The default: CPU image plpp:latest (docker/Dockerfile): OpenVINO bf16 on
# nodes whose CPU computes bf16 (AMX or AVX-512 BF16), else ONNX Runtime CPU.
#
#   kubectl apply -k docker/k8s/overlays/cpu -n NAMESPACE
#
# For a registry, set newName (e.g. registry.example/plpp) and a pinned
# newTag or digest here, or in an overlay of your own on top of this one.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
images:
  - name: plpp
    newName: plpp
    newTag: latest
