# CartPole-v1 on gprl's native environment, served by the Rust workers (the base as it is):
#   kubectl apply -k deploy/kubernetes/overlays/cartpole
#   kubectl logs -f job/gprl-coordinator
# Point `images:` at the images you pushed.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
images:
  - {name: gprl-coordinator, newName: registry.example/gprl-coordinator, newTag: "0.1.0"}
  - {name: gprl-worker, newName: registry.example/gprl-worker, newTag: "0.1.0"}
  - {name: gprl-py-worker, newName: registry.example/gprl-py-worker, newTag: "0.1.0"}
replicas:
  - {name: gprl-rust-worker, count: 4}
