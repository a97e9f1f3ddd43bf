# Hopper-v5 (MuJoCo), which gprl has no native copy of: served by Python workers only. The coordinator waits for a
# worker that registers Hopper-v5 and learns its spec from the registration.
#   kubectl apply -k deploy/kubernetes/overlays/hopper
#   kubectl scale deployment/gprl-python-worker --replicas=16
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
images:
  - {name: gprl-coordinator, newName: registry.example/gprl-coordinator, newTag: "0.1.0"}
  - {name: gprl-worker, newName: registry.example/gprl-worker, newTag: "0.1.0"}
  - {name: gprl-py-worker, newName: registry.example/gprl-py-worker, newTag: "0.1.0"}
replicas:
  - {name: gprl-rust-worker, count: 0}
  - {name: gprl-python-worker, count: 4}
patches:
  - target: {kind: Job, name: gprl-coordinator}
    patch: |-
      - op: replace
        path: /spec/template/spec/containers/0/args
        value: [--env, Hopper-v5, --listen, "0.0.0.0:50051", --local-workers, "0",
                --token-file, /secrets/token, --metrics, "0.0.0.0:9100", --worker-wait, "1800"]
  # Hopper episodes run 1000 MuJoCo steps in Python: bigger workers, same rule (--procs = the CPU request).
  - target: {kind: Deployment, name: gprl-python-worker}
    patch: |-
      - op: replace
        path: /spec/template/spec/containers/0/resources
        value: {requests: {cpu: "8", memory: 4Gi}, limits: {cpu: "8", memory: 8Gi}}
