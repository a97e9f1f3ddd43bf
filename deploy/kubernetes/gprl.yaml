# One training run on Kubernetes: a coordinator Job (with a Service in front of it) and a Deployment of
# workers. The image `gprl:latest` must contain /usr/local/bin/gprl and /usr/local/bin/gprl-worker (build it
# from this repository and push it to your own registry). Create the token first:
#   kubectl create secret generic gprl-token --from-literal=token="$(openssl rand -hex 32)"
# Scale workers with: kubectl scale deployment/gprl-worker --replicas=20
apiVersion: batch/v1
kind: Job
metadata:
  name: gprl-coordinator
spec:
  backoffLimit: 0
  template:
    metadata:
      labels: {app: gprl-coordinator}
    spec:
      restartPolicy: Never
      # SIGTERM makes gprl checkpoint and tell the workers to stop; give it time to do so.
      terminationGracePeriodSeconds: 30
      containers:
        - name: gprl
          image: gprl:latest
          args: [gprl, train, --env, CartPole-v1, --out, /runs/cartpole, --listen, "0.0.0.0:50051",
                 --local-workers, "0", --token-file, /secrets/token, --metrics, "0.0.0.0:9100"]
          ports:
            - {name: grpc, containerPort: 50051}
            - {name: metrics, containerPort: 9100}
          readinessProbe:
            grpc: {port: 50051, service: gprl.v1.Coordinator}
          volumeMounts:
            - {name: token, mountPath: /secrets, readOnly: true}
            - {name: runs, mountPath: /runs}
      volumes:
        - name: token
          secret: {secretName: gprl-token}
        - name: runs
          emptyDir: {}   # use a PersistentVolumeClaim to keep the run directory (and resume from it)
---
apiVersion: v1
kind: Service
metadata:
  name: gprl-coordinator
spec:
  selector: {app: gprl-coordinator}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc}
    - {name: metrics, port: 9100, targetPort: metrics}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: gprl-worker
spec:
  replicas: 4
  selector:
    matchLabels: {app: gprl-worker}
  template:
    metadata:
      labels: {app: gprl-worker}
    spec:
      containers:
        - name: worker
          image: gprl:latest
          # Workers exit 0 when the run is over; the Deployment restarts them for the next run. They retry an
          # unreachable coordinator for --reconnect-timeout seconds.
          args: [gprl-worker, --coordinator, "http://gprl-coordinator:50051", --slots, "4",
                 --token-file, /secrets/token, --reconnect-timeout, "3600"]
          resources:
            requests: {cpu: "4"}
            limits: {cpu: "4"}
          volumeMounts:
            - {name: token, mountPath: /secrets, readOnly: true}
      volumes:
        - name: token
          secret: {secretName: gprl-token}
