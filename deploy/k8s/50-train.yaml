apiVersion: batch/v1
kind: Job
metadata:
  name: twolayer-train
  labels:
    app.kubernetes.io/name: twolayer
    twolayer/stage: train
spec:
  backoffLimit: 3
  template:
    metadata:
      labels:
        app.kubernetes.io/name: twolayer
        twolayer/stage: train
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
              twolayer train --config configs/small.toml --data dataset --run run --resume
          resources:
            requests:
              cpu: "8"
              memory: 16Gi
          volumeMounts:
            - name: work
              mountPath: /work
      volumes:
        - name: work
          persistentVolumeClaim:
            claimName: twolayer-work
