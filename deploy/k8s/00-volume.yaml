# The shared folder every task reads and writes (capture, shards, merged outputs, runs): a
# ReadWriteMany volume (NFS, CephFS, EFS, Filestore…). Copy the capture to /work/capture first.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: twolayer-work
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 200Gi
