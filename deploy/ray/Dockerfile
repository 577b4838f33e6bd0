# Image for every node of a doorpass Ray cluster (head, rollout and training workers), named by
# deploy/ray/raycluster.yaml:
#   docker build -f deploy/ray/Dockerfile -t doorpass:0.1.0 .
# The same image runs on GPU nodes: torch's wheels from PyPI carry the CUDA libraries, and the
# node's NVIDIA container runtime provides the driver.
FROM rayproject/ray:2.61.0-py311
# Mesa's EGL for offscreen MuJoCo rendering on CPUs: libegl1 is only glvnd's dispatcher, the
# Mesa EGL vendor (libegl-mesa0) and its software rasterizer (libgl1-mesa-dri) are named because
# --no-install-recommends would leave them out. deploy/ray/Dockerfile.dockerignore keeps the
# checkout's .venv and .git out of the build context.
USER root
RUN apt-get update && apt-get install -y --no-install-recommends \
        libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libglvnd0 \
    && rm -rf /var/lib/apt/lists/*
USER ray
COPY --chown=ray . /home/ray/doorpass
RUN pip install --no-cache-dir /home/ray/doorpass
ENV MUJOCO_GL=egl LP_NUM_THREADS=1 OMP_NUM_THREADS=1
