# Score every checkpoint of the training experiment not scored yet, in simulation on the `rollouts`
# workers, and log the success rates back to the runs (deploy/ray/raycluster.yaml):
#
#   kubectl apply -f deploy/ray/rayjob-evaluate.yaml
#   kubectl logs -f job/doorpass-evaluate
#
# Without --once the evaluator keeps watching for new checkpoints (a long-running job).
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: doorpass-evaluate
spec:
  clusterSelector:
    ray.io/cluster: doorpass
  entrypoint: doorpass evaluator serve --once --episodes 50 --workers 32 --json
  metadata:
    doorpass_command: evaluator
