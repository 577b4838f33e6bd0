# Image for every node of a doorpass Ray cluster (head and rollout workers).
#   docker build -f deploy/ray/Dockerfile -t doorpass:0.1.0 .
FROM rayproject/ray:2.61.0-py311
# Mesa's EGL for offscreen MuJoCo rendering on CPUs.
USER root
RUN apt-get update && apt-get install -y --no-install-recommends libegl1 libgl1 libglvnd0 \
    && rm -rf /var/lib/apt/lists/*
USER ray
COPY --chown=ray . /home/ray/doorpass
RUN pip install --no-cache-dir /home/ray/doorpass
ENV MUJOCO_GL=egl LP_NUM_THREADS=1 OMP_NUM_THREADS=1
