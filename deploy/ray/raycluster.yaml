# A doorpass Ray cluster on Kubernetes (KubeRay >= 1.5.1).
#
#   kubectl apply -f deploy/ray/raycluster.yaml
#   kubectl port-forward svc/doorpass-head-svc 8265:8265
#   doorpass jobs submit --address http://127.0.0.1:8265 \
#       collect --store /data/demos.zarr --episodes 1000 --workers 32
#
# The store lives on the head's volume (/data): the collector's driver runs there (a Ray job's
# driver runs on the head) and is the only writer; rollout workers send episodes back through
# Ray's object store and mount nothing. Trainers read the same volume (ReadWriteMany) or a copy.
# Token authentication: KubeRay generates the token Secret and sets RAY_AUTH_MODE/RAY_AUTH_TOKEN
# in every pod; to submit from outside, copy that token (the Secret's auth_token key; `kubectl get
# secrets` lists it) into ~/.ray/auth_token on your machine.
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
  headGroupSpec:
    rayStartParams:
      dashboard-host: "0.0.0.0"
      # The head runs the driver (the store writer) and the dashboard, not rollouts.
      num-cpus: "0"
    template:
      spec:
        containers:
          - name: ray-head
            image: doorpass:0.1.0  # deploy/ray/Dockerfile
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
    - groupName: rollouts
      replicas: 4
      minReplicas: 1
      maxReplicas: 32
      rayStartParams: {}
      template:
        spec:
          containers:
            - name: ray-worker
              image: doorpass:0.1.0
              # One rollout per CPU: each Ray worker renders and simulates single-threaded
              # (MUJOCO_GL=egl, LP_NUM_THREADS=OMP_NUM_THREADS=1 from the image and the collector).
              resources:
                requests: {cpu: "8", memory: 16Gi}
                limits: {cpu: "8", memory: 16Gi}
