# Rust workers (gprl's native environments). Each pod simulates as many episodes at once as the cores it requests:
# --slots is the CPU request itself (GPRL_SLOTS, from resourceFieldRef, rounded up to whole cores), so changing the
# request changes the slots and the two cannot disagree.
# Workers exit 0 when the run is over (the Deployment starts them again for the next run) and retry an
# unreachable coordinator for --reconnect-timeout seconds. No probes: a worker serves no port, and each way it can
# fail ends its process, which the Deployment restarts; its coordinator's health is the coordinator's probes' job.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: gprl-rust-worker
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: gprl-rust-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: gprl-rust-worker
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: worker
          image: gprl-worker
          command: [gprl-worker]
          args: [--coordinator, "http://gprl-coordinator:50051", --slots, "$(GPRL_SLOTS)",
                 --token-file, /secrets/token, --reconnect-timeout, "3600"]
          env:
            - name: GPRL_SLOTS
              valueFrom:
                resourceFieldRef: {containerName: worker, resource: requests.cpu, divisor: "1"}
          resources:
            requests: {cpu: "4", memory: 256Mi}
            limits: {cpu: "4", memory: 1Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
          volumeMounts:
            - {name: token, mountPath: /secrets, readOnly: true}
      volumes:
        - name: token
          secret: {secretName: gprl-token}
