# The coordinator. A Job rather than a StatefulSet: a run ends, and a finished run should stay finished rather than
# be restarted. It keeps its run directory on a PersistentVolumeClaim and starts through gprl-train-or-resume, so a
# pod that is evicted, rescheduled or killed (SIGTERM: gprl checkpoints the last whole generation, tells the
# workers to stop and exits non-zero) is replaced by one that resumes the checkpoint, with the same final result as
# an uninterrupted run; backoffLimit bounds how many times.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: gprl-runs
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: gprl-coordinator
spec:
  backoffLimit: 10
  template:
    metadata:
      labels:
        app.kubernetes.io/name: gprl-coordinator
    spec:
      # OnFailure restarts a crashed container in the same pod (same volume); an evicted pod is replaced.
      restartPolicy: OnFailure
      # SIGTERM makes gprl abandon the batch in flight, keep the last checkpoint and tell the workers to exit.
      terminationGracePeriodSeconds: 60
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        # The volume is writable by the image's user.
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: coordinator
          image: gprl-coordinator
          command: [gprl-train-or-resume]
          args: [--env, CartPole-v1, --listen, "0.0.0.0:50051", --local-workers, "0",
                 --token-file, /secrets/token, --metrics, "0.0.0.0:9100"]
          env:
            - name: GPRL_RUN_DIR
              value: /runs/run
          ports:
            - {name: grpc, containerPort: 50051}
            - {name: metrics, containerPort: 9100}
          # All three ask the gRPC health service (grpc.health.v1), which the coordinator serves from the moment it
          # listens, while it waits for workers too; CPU work runs off the runtime that answers it. Kubernetes'
          # grpc probes speak plain text: with --tls-cert, use an exec probe of gprl-health --tls-ca instead.
          startupProbe:
            grpc: {port: 50051, service: gprl.v1.Coordinator}
            periodSeconds: 2
            failureThreshold: 60
          readinessProbe:
            grpc: {port: 50051, service: gprl.v1.Coordinator}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50051, service: gprl.v1.Coordinator}
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          resources:
            # With --local-workers 0 the coordinator only runs the evolution and the service: one core.
            requests: {cpu: "1", memory: 512Mi}
            limits: {memory: 2Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
          volumeMounts:
            - {name: token, mountPath: /secrets, readOnly: true}
            - {name: runs, mountPath: /runs}
      volumes:
        - name: token
          secret: {secretName: gprl-token}
        - name: runs
          persistentVolumeClaim: {claimName: gprl-runs}
---
apiVersion: v1
kind: Service
metadata:
  name: gprl-coordinator
spec:
  selector:
    app.kubernetes.io/name: gprl-coordinator
  ports:
    - {name: grpc, port: 50051, targetPort: grpc}
    - {name: metrics, port: 9100, targetPort: metrics}
