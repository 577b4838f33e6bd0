"""The same training as a Ray Train job: ``workers`` data-parallel copies of the loop under DDP.

Ray Train's ``TorchTrainer`` starts the workers and their process group (gloo on CPUs, NCCL on
GPUs); every worker runs :func:`doorpass.services.trainer.loop.run_training` on its share of each
batch (``batch_size / workers`` windows), and rank 0 logs to the command's MLflow run and writes its
checkpoints, so resuming works as for one process and the summary is read back from the run.
Workers read the store by path: on several machines it must be on a shared filesystem at the same
path (``docs/training.md``).
"""

from __future__ import annotations

import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

from doorpass.cluster import cluster_address, ray_cluster
from doorpass.config import config_from_mapping
from doorpass.errors import DoorpassError
from doorpass import tracking
from doorpass.services.trainer.config import TrainConfig
from doorpass.services.trainer.loop import Progress, TrainJob


class DistributedTrainingError(DoorpassError):
    """The batch does not split over the workers, or a worker of the training job failed (its reason
    is given). An unreachable cluster is :class:`doorpass.cluster.RayConnectionError`."""


def run_distributed(job: TrainJob, workers: int, ray_address: str | None) -> Progress:
    """Train ``job`` on ``workers`` Ray Train workers; uses GPUs when the cluster has one per worker."""
    import ray
    from ray.train import RunConfig, ScalingConfig, TrainingFailedError
    from ray.train.torch import TorchConfig, TorchTrainer

    config = config_from_mapping(TrainConfig, job.config)
    if config.batch_size % workers:
        raise DistributedTrainingError(
            f"batch size {config.batch_size} does not split evenly over {workers} workers"
        )
    with ray_cluster(cluster_address(ray_address), num_cpus=max(workers, os.cpu_count() or 1)):
        use_gpu = ray.cluster_resources().get("GPU", 0) >= workers
        trainer = TorchTrainer(
            _worker,
            train_loop_config={"job": asdict(job)},
            torch_config=TorchConfig(backend="nccl" if use_gpu else "gloo"),
            scaling_config=ScalingConfig(num_workers=workers, use_gpu=use_gpu),
            run_config=RunConfig(name=f"doorpass-train-{job.identity}", storage_path=str(Path(job.work_dir) / "ray")),
        )
        start_step = _last_checkpoint_step(job)
        try:
            trainer.fit()
        except TrainingFailedError as error:
            raise DistributedTrainingError(_worker_reason(error)) from None
    return _progress_from_run(job, config, start_step)


def _last_checkpoint_step(job: TrainJob) -> int:
    tags = tracking.client(job.tracking_uri).get_run(job.run_id).data.tags
    return int(tags.get(tracking.LAST_STEP_TAG, 0)) if job.resume_checkpoint else 0


def _progress_from_run(job: TrainJob, config: TrainConfig, start_step: int) -> Progress:
    """What rank 0 logged: the run's last loss, parameter counts and newest checkpoint."""
    run = tracking.client(job.tracking_uri).get_run(job.run_id)
    checkpoint = run.data.tags.get(tracking.LAST_CHECKPOINT_TAG)
    local = Path(job.work_dir) / "rank0" / checkpoint if checkpoint else None
    return Progress(
        steps=config.steps,
        final_loss=run.data.metrics.get("train/loss") if start_step < config.steps else None,
        start_step=start_step,
        checkpoint=checkpoint,
        checkpoint_dir=str(local) if local is not None and local.is_dir() else None,
        parameters=int(run.data.params["parameters"]),
        trainable_parameters=int(run.data.params["trainable_parameters"]),
    )


def _worker(loop_config: dict[str, Any]) -> None:
    """One Ray Train worker: the training loop on its rank's device (rank 0 logs to MLflow)."""
    import ray.train
    import ray.train.torch
    import torch

    from doorpass.services.trainer.loop import run_training

    torch.set_num_threads(max(1, int(os.environ.get("OMP_NUM_THREADS", "1"))))
    context = ray.train.get_context()
    run_training(
        TrainJob(**loop_config["job"]),
        rank=context.get_world_rank(),
        world_size=context.get_world_size(),
        device=ray.train.torch.get_device(),
    )


def _worker_reason(error: Exception) -> str:
    """The first worker's own message (one line) rather than Ray's traceback dump."""
    failures = getattr(error, "worker_failures", None) or {}
    for rank in sorted(failures):
        failure = failures[rank]
        cause = getattr(failure, "cause", None) or failure
        text = str(cause).strip().splitlines()
        return f"training worker {rank} failed: {text[-1] if text else type(cause).__name__}"
    text = str(error).strip().splitlines()
    return f"Ray training failed: {text[0] if text else type(error).__name__}"
