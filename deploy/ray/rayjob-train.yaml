# Train on the doorpass RayCluster's GPU workers (deploy/ray/raycluster.yaml, group `training`):
#
#   kubectl apply -f deploy/ray/rayjob-train.yaml
#   kubectl logs -f job/doorpass-train
#
# --workers 2 runs a Ray Train job of two data-parallel workers, one GPU each (NCCL), when the
# cluster has two GPUs as it starts; each reads the store from the shared volume (or s3://). The
# run, its curves and its checkpoints go to the tracking server of MLFLOW_TRACKING_URI (ConfigMap
# doorpass-env).
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: doorpass-train
spec:
  clusterSelector:
    ray.io/cluster: doorpass
  entrypoint: doorpass train --store /data/demos.zarr --config paper --workers 2 --json
  metadata:
    doorpass_command: train
