#!/usr/bin/env bash
# Join this machine to a doorpass Ray cluster as a rollout node.
#
#   deploy/ray/start-worker.sh HEAD_IP
#
# Needs the head's token at ~/.ray/auth_token (or RAY_AUTH_TOKEN_PATH) and doorpass installed.
# Rollout nodes need no access to the store: episodes travel back to the writer through Ray.
set -euo pipefail

HEAD_IP="${1:?usage: start-worker.sh HEAD_IP}"
CPUS="${CPUS:-$(nproc)}"
export MUJOCO_GL="${MUJOCO_GL:-egl}" LP_NUM_THREADS=1 OMP_NUM_THREADS=1

ray start --address "$HEAD_IP:6379" --num-cpus "$CPUS"
