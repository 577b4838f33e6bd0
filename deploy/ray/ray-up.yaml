# An on-premise doorpass Ray cluster started by `ray up` over SSH (provider type local: machines you
# have, no cloud). docs/deploy.md, "Many machines with `ray up`", walks through it.
#
#   1. replace HEAD_IP and WORKER_IP_* below with the machines' addresses, ssh_user and
#      ssh_private_key with an account that can SSH to all of them without a password, and
#      MLFLOW_TRACKING_URI with the team's tracking server;
#   2. from the root of this checkout: ray up deploy/ray/ray-up.yaml --yes
#   3. submit work from this machine, e.g.
#      doorpass jobs submit --address http://HEAD_IP:8265 collect --store /data/demos.zarr --episodes 1000 --workers 64
#   4. stop it: ray down deploy/ray/ray-up.yaml --yes
#
# Every node gets this checkout (file_mounts) and installs it into ~/doorpass-venv (Python >= 3.11
# and Mesa's EGL must be on the machines: apt-get install python3-venv libegl1 libegl-mesa0
# libgl1-mesa-dri). Ray finds each node's CPUs and GPUs itself: list GPU machines among the workers
# and `doorpass train --workers N` uses their GPUs; rollouts use every node's CPUs.
#
# Token authentication (auth_mode: token): `ray up` ships this machine's ~/.ray/auth_token (made
# first if there is none) to the head, which passes it to the workers; `doorpass jobs` from this
# machine then authenticates with the same file.
#
# The store: the head holds it (--store /data/demos.zarr, a path on the head; training workers
# read it from a shared filesystem mounted at the same path), or object storage
# (--store s3://BUCKET/demos.zarr, credentials in AWS_* variables set on the nodes).
cluster_name: doorpass
auth_mode: token

provider:
  type: local
  head_ip: HEAD_IP
  worker_ips: [WORKER_IP_1, WORKER_IP_2]

auth:
  ssh_user: doorpass
  ssh_private_key: ~/.ssh/id_ed25519

file_mounts:
  ~/doorpass: .
rsync_exclude: [.git, .venv, work, mlruns, "*.zarr", "**/__pycache__"]

setup_commands:
  - python3 -m venv ~/doorpass-venv && ~/doorpass-venv/bin/pip install --quiet ~/doorpass

# One rollout per core, single-threaded, offscreen rendering: every Ray worker process inherits it.
# On the head also the team's tracking server (deploy/mlflow), for the jobs' drivers that run there.
head_start_ray_commands:
  - ~/doorpass-venv/bin/ray stop
  - >-
    MUJOCO_GL=egl LP_NUM_THREADS=1 OMP_NUM_THREADS=1 MLFLOW_TRACKING_URI=http://mlflow.lab.internal:5000
    ~/doorpass-venv/bin/ray start --head --port=6379 --dashboard-host=0.0.0.0 --dashboard-port=8265
    --autoscaling-config=~/ray_bootstrap_config.yaml
worker_start_ray_commands:
  - ~/doorpass-venv/bin/ray stop
  - >-
    MUJOCO_GL=egl LP_NUM_THREADS=1 OMP_NUM_THREADS=1
    ~/doorpass-venv/bin/ray start --address=$RAY_HEAD_IP:6379
