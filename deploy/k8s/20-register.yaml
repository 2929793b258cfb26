apiVersion: batch/v1
kind: Job
metadata:
  name: twolayer-register
  labels:
    app.kubernetes.io/name: twolayer
    twolayer/stage: register
spec:
  # An Indexed Job: task k gets JOB_COMPLETION_INDEX = k (0-based), and TWOLAYER_SHARDS tells
  # twolayer the count (Kubernetes does not put completions in the environment): shard k+1 of 4.
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimit: 3
  template:
    metadata:
      labels:
        app.kubernetes.io/name: twolayer
        twolayer/stage: register
    spec:
      restartPolicy: OnFailure
      containers:
        - name: twolayer
          # An image with the twolayer binary on PATH (docs/scale.md).
          image: twolayer:latest
          workingDir: /work
          command: [sh, -c]
          args:
            - >-
              twolayer register --capture capture --config configs/register-array.toml --templates templates --out register/shard-$((JOB_COMPLETION_INDEX + 1))
          env:
            - name: TWOLAYER_SHARDS
              value: "4"
          resources:
            requests:
              cpu: "2"
              memory: 8Gi
          volumeMounts:
            - name: work
              mountPath: /work
      volumes:
        - name: work
          persistentVolumeClaim:
            claimName: twolayer-work
