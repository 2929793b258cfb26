apiVersion: batch/v1
kind: Job
metadata:
  name: twolayer-templates
  labels:
    app.kubernetes.io/name: twolayer
    twolayer/stage: templates
spec:
  backoffLimit: 3
  template:
    metadata:
      labels:
        app.kubernetes.io/name: twolayer
        twolayer/stage: templates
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
              twolayer register --capture capture --config configs/register-array.toml --frames 0..30 --out templates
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
