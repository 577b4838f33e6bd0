#!/usr/bin/env bash
# Start the Ray head node of a doorpass cluster on this machine (the machine that holds the store).
#
#   deploy/ray/start-head.sh                 # then, on every other machine:
#   deploy/ray/start-worker.sh HEAD_IP
#
# doorpass must be installed on every node (pip install doorpass, or the project's venv on PATH).
# Ray 2.61 turns token authentication on by default, and `ray start --head` refuses to start
# without a token: this script makes ~/.ray/auth_token first if there is none (`ray get-auth-token
# --generate`); copy that file to every worker and to every machine that submits jobs
# (or point RAY_AUTH_TOKEN_PATH at a copy).
set -euo pipefail

HEAD_IP="${HEAD_IP:-$(hostname -I | awk '{print $1}')}"
CPUS="${CPUS:-$(nproc)}"

# One rollout per core, single-threaded, offscreen rendering (set here so every worker inherits it).
export MUJOCO_GL="${MUJOCO_GL:-egl}" LP_NUM_THREADS=1 OMP_NUM_THREADS=1

ray get-auth-token --generate >/dev/null  # keeps an existing token

ray start --head \
  --node-ip-address "$HEAD_IP" \
  --port 6379 \
  --dashboard-host 0.0.0.0 --dashboard-port 8265 \
  --num-cpus "$CPUS"

cat <<INFO
head is up.
  collect here:   doorpass collect --store /data/demos.zarr --episodes 1000 --workers 64 --ray-address $HEAD_IP:6379
  submit a job:   doorpass jobs submit --address http://$HEAD_IP:8265 collect --store /data/demos.zarr --episodes 1000 --workers 64
  token:          ssh WORKER mkdir -p .ray && scp ~/.ray/auth_token WORKER:.ray/auth_token
INFO
