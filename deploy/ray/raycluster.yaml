# A doorpass Ray cluster on Kubernetes (KubeRay >= 1.6: authOptions.secretName). docs/deploy.md,
# "Kubernetes (KubeRay)", walks through it; in short:
#
#   kubectl create secret generic doorpass-ray-token --from-literal=auth_token="$(ray get-auth-token --generate)"
#   kubectl apply -f deploy/ray/raycluster.yaml
#   kubectl port-forward svc/doorpass-head-svc 8265:8265
#   doorpass jobs submit --address http://127.0.0.1:8265 collect --store /data/demos.zarr --episodes 1000 --workers 32
#
# or one of deploy/ray/rayjob-*.yaml. Every pod runs the image of deploy/ray/Dockerfile
# (doorpass:0.1.0; push it to a registry your cluster pulls from and name it so below).
#
# Token authentication: KubeRay sets RAY_AUTH_MODE=token and RAY_AUTH_TOKEN (from the Secret's
# auth_token key) in every Ray container and in a RayJob's submitter. The Secret is made from your
# own ~/.ray/auth_token, so `doorpass jobs` from your machine authenticates as it is.
#
# The store: the collector's driver (on the head) is its only writer; rollout workers send episodes
# back through Ray and mount nothing. Training workers read it. Either a ReadWriteMany volume
# mounted at /data on the head and the training workers (as below, --store /data/demos.zarr), or
# object storage (--store s3://BUCKET/demos.zarr) with the credentials of the optional Secret
# doorpass-object-store (AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_ENDPOINT_URL).
apiVersion: v1
kind: ConfigMap
metadata:
  name: doorpass-env
data:
  # The team's tracking server and model registry (deploy/mlflow): runs, checkpoints, evaluations.
  MLFLOW_TRACKING_URI: http://mlflow.lab.internal:5000
  # Offscreen rendering on CPUs (Mesa EGL, in the image); one thread per rollout.
  MUJOCO_GL: egl
  LP_NUM_THREADS: "1"
  OMP_NUM_THREADS: "1"
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: doorpass-store
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 500Gi
---
apiVersion: ray.io/v1
kind: RayCluster
metadata:
  name: doorpass
spec:
  rayVersion: "2.61.0"
  authOptions:
    mode: token
    secretName: doorpass-ray-token
  headGroupSpec:
    rayStartParams:
      dashboard-host: "0.0.0.0"
      # The head runs the drivers (the store's writer, the trainer's controller) and the job
      # server, not rollouts.
      num-cpus: "0"
    template:
      spec:
        containers:
          - name: ray-head
            image: doorpass:0.1.0
            envFrom:
              - configMapRef: {name: doorpass-env}
              - secretRef: {name: doorpass-object-store, optional: true}
            resources:
              requests: {cpu: "4", memory: 16Gi}
              limits: {cpu: "4", memory: 16Gi}
            ports:
              - {containerPort: 6379, name: gcs-server}
              - {containerPort: 8265, name: dashboard}
              - {containerPort: 10001, name: client}
            volumeMounts:
              - {name: store, mountPath: /data}
        volumes:
          - name: store
            persistentVolumeClaim:
              claimName: doorpass-store
  workerGroupSpecs:
    # Rollouts (collection, evaluation): CPU only, one rollout per core, EGL rendering.
    - groupName: rollouts
      replicas: 4
      minReplicas: 0
      maxReplicas: 32
      rayStartParams: {}
      template:
        spec:
          containers:
            - name: ray-worker
              image: doorpass:0.1.0
              envFrom:
                - configMapRef: {name: doorpass-env}
              resources:
                requests: {cpu: "8", memory: 16Gi}
                limits: {cpu: "8", memory: 16Gi}
    # Training: one GPU per pod; `doorpass train --workers N` uses the GPUs when the cluster has N
    # when it starts (otherwise it trains on CPUs), so keep replicas at N or more.
    - groupName: training
      replicas: 2
      minReplicas: 0
      maxReplicas: 8
      rayStartParams: {}
      template:
        spec:
          tolerations:
            - {key: nvidia.com/gpu, operator: Exists, effect: NoSchedule}
          containers:
            - name: ray-worker
              image: doorpass:0.1.0
              envFrom:
                - configMapRef: {name: doorpass-env}
                - secretRef: {name: doorpass-object-store, optional: true}
              resources:
                requests: {cpu: "8", memory: 64Gi, nvidia.com/gpu: "1"}
                limits: {cpu: "8", memory: 64Gi, nvidia.com/gpu: "1"}
              volumeMounts:
                - {name: store, mountPath: /data}
                # The data loader's worker processes pass batches through shared memory.
                - {name: shm, mountPath: /dev/shm}
          volumes:
            - name: store
              persistentVolumeClaim:
                claimName: doorpass-store
            - name: shm
              emptyDir: {medium: Memory, sizeLimit: 16Gi}
