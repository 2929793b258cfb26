apiVersion: batch/v1
kind: Job
metadata:
  name: twolayer-dataset-aligned
  labels:
    app.kubernetes.io/name: twolayer
    twolayer/stage: dataset-aligned
spec:
  backoffLimit: 3
  template:
    metadata:
      labels:
        app.kubernetes.io/name: twolayer
        twolayer/stage: dataset-aligned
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
              twolayer dataset --capture capture --registered align.merged --out dataset-aligned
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
