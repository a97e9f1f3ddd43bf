# Python workers (gymnasium's environments: MuJoCo, Box2D, classic control with --env-impl gymnasium). None by
# default: a Python worker refuses a run of a native environment, which the Rust workers serve; the hopper overlay
# turns them on. --procs is the CPU request (GPRL_SLOTS, from resourceFieldRef), as --slots is for the Rust worker.
# No probes, for the reasons given in rust-worker.yaml.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: gprl-python-worker
spec:
  replicas: 0
  selector:
    matchLabels:
      app.kubernetes.io/name: gprl-python-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: gprl-python-worker
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: worker
          image: gprl-py-worker
          command: [gprl-py-worker]
          args: [--coordinator, "http://gprl-coordinator:50051", --procs, "$(GPRL_SLOTS)",
                 --token-file, /secrets/token, --reconnect-timeout, "3600"]
          env:
            - name: GPRL_SLOTS
              valueFrom:
                resourceFieldRef: {containerName: worker, resource: requests.cpu, divisor: "1"}
          resources:
            requests: {cpu: "4", memory: 2Gi}
            limits: {cpu: "4", memory: 4Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
          volumeMounts:
            - {name: token, mountPath: /secrets, readOnly: true}
            # multiprocessing's forkserver keeps its socket in /tmp; the root filesystem is read-only.
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: token
          secret: {secretName: gprl-token}
        - name: tmp
          emptyDir: {medium: Memory, sizeLimit: 16Mi}
