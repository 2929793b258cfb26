apiVersion: batch/v1
kind: Job
metadata:
  name: twolayer-align-merge
  labels:
    app.kubernetes.io/name: twolayer
    twolayer/stage: align-merge
spec:
  backoffLimit: 3
  template:
    metadata:
      labels:
        app.kubernetes.io/name: twolayer
        twolayer/stage: align-merge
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
              twolayer merge --parts align/shard-*[0-9] --out align.merged
          resources:
            requests:
              cpu: "1"
              memory: 4Gi
          volumeMounts:
            - name: work
              mountPath: /work
      volumes:
        - name: work
          persistentVolumeClaim:
            claimName: twolayer-work
