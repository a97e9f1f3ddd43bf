# One gprl training run on Kubernetes: the coordinator (a Job with a PersistentVolumeClaim for its run directory, and
# a Service in front of it), and two worker Deployments, Rust (gprl's native environments) and Python (gymnasium's:
# MuJoCo, Box2D). Apply an overlay, not this base: overlays/cartpole or overlays/hopper.
#
# Before the first apply, create the run's token (the Secret every pod mounts at /secrets/token):
#   kubectl create secret generic gprl-token \
#     --from-literal=token="$(head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n')"
# Images: build deploy/docker/rust.Dockerfile (targets coordinator, worker) and deploy/docker/python.Dockerfile,
# push them to your registry, and point the overlay's `images:` at them.
# Scale workers at any time, the run does not change (it depends only on its config and seed):
#   kubectl scale deployment/gprl-rust-worker --replicas=20
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/part-of: gprl
resources:
  - coordinator.yaml
  - rust-worker.yaml
  - python-worker.yaml
