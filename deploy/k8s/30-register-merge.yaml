apiVersion: batch/v1
kind: Job
metadata:
  name: twolayer-register-merge
  labels:
    app.kubernetes.io/name: twolayer
    twolayer/stage: register-merge
spec:
  backoffLimit: 3
  template:
    metadata:
      labels:
        app.kubernetes.io/name: twolayer
        twolayer/stage: register-merge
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
              twolayer merge --parts register/shard-*[0-9] --out register.merged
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
