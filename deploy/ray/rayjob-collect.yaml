# Collect expert demonstrations on the doorpass RayCluster (deploy/ray/raycluster.yaml) as a RayJob:
#
#   kubectl apply -f deploy/ray/rayjob-collect.yaml
#   kubectl logs -f job/doorpass-collect          # the submitter follows the job's output
#
# The driver runs on the head and writes the store there (/data, the cluster's shared volume, or
# an s3:// URL); the rollouts run on the `rollouts` workers. The same command run again after an
# interruption completes the missing episodes (delete the RayJob, apply it again).
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: doorpass-collect
spec:
  clusterSelector:
    ray.io/cluster: doorpass
  entrypoint: doorpass collect --store /data/demos.zarr --episodes 1000 --workers 32 --seed 0 --json
  metadata:
    doorpass_command: collect
