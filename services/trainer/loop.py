"""The training loop: one process, or one worker of a Ray Train job (rank ``rank`` of ``world_size``).

Each step: wait for a batch, forward under bf16 autocast on CUDA, check the loss, backward (DDP
averages gradients across workers), check and log the gradient norm, AdamW step, learning-rate
schedule step, EMA update. Rank 0 logs to MLflow and writes checkpoints; every rank reaches the same
verdict on a non-finite loss because the loss is averaged across ranks before it is checked.
"""

from __future__ import annotations

import contextlib
import math
import shutil
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from doorpass.config import config_from_mapping
from doorpass.errors import DoorpassError
from doorpass.policy.base import Policy
from doorpass.policy.ema import EMA
from doorpass.policy.normalize import stats_from_json
from doorpass.progress import ProgressMeter
from doorpass.services.trainer import checkpoints, tracking
from doorpass.services.trainer.config import TrainConfig, resolve_policy_config
from doorpass.services.trainer.data import EpisodeSet, batches, dataset_tags, select_episodes, training_windows
from doorpass.services.trainer.optim import build_optimizer, build_scheduler
from doorpass.services.trainer.state import TrainingState, load_state, save_state
from doorpass.tracking import checkpoint_artifact, download_artifacts


class TrainingDiverged(DoorpassError):
    """The loss or the gradient norm became NaN or infinite; the run stopped at that step."""


@dataclass
class TrainJob:
    """Everything a training process needs; JSON-ready, so Ray can ship it to every worker."""

    preset: str
    """Train preset name (``configs/train``)."""
    config: dict[str, Any]
    """``config_to_dict`` of the resolved :class:`TrainConfig`."""
    store: str
    episode_keys: list[str]
    stats: dict[str, Any]
    """Normalization statistics (``stats_to_json``) for a policy built from scratch."""
    tracking_uri: str
    run_id: str
    identity: str
    work_dir: str
    """Local folder of this run's checkpoints (``./work/train/<identity>``)."""
    resume_checkpoint: str | None = None
    """Artifact path of the run's checkpoint to resume from, if any."""
    init_from: str | None = None
    """Fine-tuning source as given on the command line (resolved by each process)."""
    lora_rank: int | None = None


@dataclass
class Progress:
    """What the loop reports back."""

    steps: int
    final_loss: float | None
    start_step: int
    checkpoint: str | None
    """Artifact path of the run's newest checkpoint."""
    checkpoint_dir: str | None
    """Local folder of the last checkpoint."""
    parameters: int
    trainable_parameters: int


def device_for(rank_device: torch.device | None = None) -> torch.device:
    """``rank_device`` (Ray Train's choice for a worker), else CUDA when present, else the CPU."""
    if rank_device is not None:
        return rank_device
    return torch.device("cuda") if torch.cuda.is_available() else torch.device("cpu")


class LossModule(nn.Module):
    """``forward(batch)`` is the policy's training loss, so DDP's hooks run on every step."""

    def __init__(self, policy: Policy):
        super().__init__()
        self.policy = policy

    def forward(self, batch: dict[str, Any]) -> Tensor:
        return self.policy.compute_loss(batch)


@dataclass
class _Trainee:
    """A policy with its optimizer, schedule and EMA, at step ``start_step``."""

    policy: Policy
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LambdaLR
    ema: EMA | None
    start_step: int


def run_training(job: TrainJob, rank: int = 0, world_size: int = 1, device: torch.device | None = None) -> Progress:
    """Train ``job`` from its last checkpoint (or from scratch) to ``config.steps``."""
    config = config_from_mapping(TrainConfig, job.config)
    device = device_for(device)
    work = Path(job.work_dir) / (f"rank{rank}" if world_size > 1 else "")
    trainee = _prepare(job, config, rank, device, work)
    policy, optimizer, scheduler, ema = trainee.policy, trainee.optimizer, trainee.scheduler, trainee.ema
    counts = {"parameters": policy.parameter_count(), "trainable_parameters": policy.parameter_count(True)}
    logger = tracking.RunLogger(job.tracking_uri, job.run_id, config.log_every) if rank == 0 else None
    if logger is not None:
        print_parameter_counts(job.preset, policy.name, counts)
        logger.log_params({k: str(v) for k, v in counts.items()})
    result = Progress(config.steps, None, trainee.start_step, job.resume_checkpoint, None, **counts)
    if trainee.start_step >= config.steps:
        return result

    module: nn.Module = LossModule(policy)
    if world_size > 1:
        ids = [device.index] if device.type == "cuda" else None
        module = nn.parallel.DistributedDataParallel(module, device_ids=ids)
    episode_keys = tuple(job.episode_keys)
    stream = _batch_stream(job, config, policy, episode_keys, trainee.start_step, rank, world_size)
    bf16 = config.bf16 and device.type == "cuda"
    autocast = torch.autocast("cuda", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
    clip = config.optimizer.max_grad_norm if config.optimizer.max_grad_norm is not None else math.inf
    trainable = [p for p in policy.parameters() if p.requires_grad]

    # rank 0 alone reports; in a Ray Train job its stderr is a worker log, so it writes plain lines
    meter = ProgressMeter("train", config.steps, "steps", trainee.start_step) if rank == 0 else None
    try:
        for step in range(trainee.start_step, config.steps):
            started = time.perf_counter()
            batch = _to_device(next(stream), device)
            waited = time.perf_counter() - started
            with autocast:
                loss = module(batch)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = float(torch.nn.utils.clip_grad_norm_(trainable, clip))
            result.final_loss = _mean_across_ranks(loss.detach().float(), world_size)
            _refuse_non_finite(result.final_loss, grad_norm, step + 1, result.checkpoint)
            optimizer.step()
            lr = scheduler.get_last_lr()[0]
            scheduler.step()
            if ema is not None:
                ema.update(policy)
            elapsed = time.perf_counter() - started
            done = step + 1
            checkpoint_due = done % config.checkpoint_every == 0 or done == config.steps
            if checkpoint_due and world_size > 1:
                _check_ranks_agree(policy, done)
            grown = None
            if checkpoint_due and done < config.steps:
                grown = _grown_episode_set(job, config, episode_keys, world_size, device)
            if grown is not None:
                stream.close()
                episode_keys = grown.keys
                stream = _batch_stream(job, config, policy, episode_keys, done, rank, world_size)
                if logger is not None:
                    logger.set_tags(dataset_tags(grown))
                if meter is not None:
                    meter.message(f"store grew: {len(episode_keys)} episodes from step {done} on")
            if logger is None:
                continue
            metrics = {
                "train/loss": result.final_loss,
                "train/lr": lr,
                "train/grad_norm": grad_norm,
                "train/samples_per_s": config.batch_size / elapsed,
                "train/data_wait_fraction": waited / elapsed,
            }
            logger.log_metrics(metrics, step=done)
            if checkpoint_due:
                state = TrainingState(done, job.identity, scheduler.state_dict())
                folder, artifact = _write_checkpoint(job, trainee, state, work, final=done == config.steps)
                logger.log_checkpoint(folder, artifact, done)
                _drop_older(folder)
                result.checkpoint, result.checkpoint_dir = artifact, str(folder)
            if meter is not None:
                meter.advance(note=f"loss {result.final_loss:.4g}")
    finally:
        if meter is not None:
            meter.close()
        if logger is not None:
            logger.flush()
    return result


def _batch_stream(
    job: TrainJob,
    config: TrainConfig,
    policy: Policy,
    episode_keys: tuple[str, ...],
    start_step: int,
    rank: int,
    world_size: int,
) -> Iterator[dict]:
    """This rank's batches of the windows of ``episode_keys`` from ``start_step`` on."""
    return batches(
        training_windows(job.store, episode_keys, policy.config),
        config.batch_size // world_size,
        config.data.num_workers,
        config.data.prefetch_factor,
        seed=config.seed,
        start_step=start_step,
        rank=rank,
        world_size=world_size,
    )


def _grown_episode_set(
    job: TrainJob, config: TrainConfig, episode_keys: tuple[str, ...], world_size: int, device: torch.device
) -> EpisodeSet | None:
    """The store's episode set if it grew since ``episode_keys``, else ``None``.

    Every rank lists the store itself; in a distributed run the new set is taken only when every
    rank listed the same one (compared by fingerprint), so all ranks keep training on equal data.
    """
    episodes = select_episodes(job.store, config)
    grown = episodes.keys != episode_keys
    if world_size > 1:
        import torch.distributed as dist

        # the 16-hex-digit fingerprint less its low 4 bits fits a signed int64; NCCL needs it on the GPU
        mark = torch.tensor([int(episodes.fingerprint, 16) >> 4], dtype=torch.int64, device=device)
        low, high = mark.clone(), mark.clone()
        dist.all_reduce(low, op=dist.ReduceOp.MIN)
        dist.all_reduce(high, op=dist.ReduceOp.MAX)
        grown = grown and bool(low == high)
    return episodes if grown else None


def _prepare(job: TrainJob, config: TrainConfig, rank: int, device: torch.device, work: Path) -> _Trainee:
    """The policy (fresh, fine-tuned from ``init_from``, or resumed) with its optimizer and EMA."""
    policy_config = resolve_policy_config(config)
    torch.manual_seed(config.seed)  # the same initial weights on every rank
    resume = None
    if job.resume_checkpoint is not None:
        resume = download_artifacts(job.tracking_uri, job.run_id, job.resume_checkpoint, work / "resume")
        policy, ema_weights, ema_step = checkpoints.resumed_policy(resume, policy_config)
    else:
        stats = stats_from_json(job.stats)
        policy = checkpoints.starting_policy(policy_config, stats, job.init_from, job.lora_rank, job.tracking_uri, work)
    policy.to(device).train()
    o = config.optimizer
    optimizer = build_optimizer(policy.parameters(), o.lr, o.betas, o.weight_decay)
    scheduler = build_scheduler(optimizer, o.warmup_steps, config.steps, o.final_lr_fraction)
    ema = EMA(policy, config.ema.power, config.ema.max_decay) if config.ema.enabled else None
    if resume is None:
        torch.manual_seed(rank_seed(config.seed, rank))
        return _Trainee(policy, optimizer, scheduler, ema, 0)
    state = load_state(resume / checkpoints.TRAINING_STATE_DIR, job.identity, optimizer)
    if rank > 0:  # the saved RNG states are rank 0's (only it writes checkpoints): draw apart again
        torch.manual_seed(rank_seed(config.seed, rank) * 1_000_003 + state.step)
    scheduler.load_state_dict(state.scheduler)
    if ema is not None and ema_weights is not None:
        ema.model.load_state_dict(ema_weights)
        ema.step = ema_step
    shutil.rmtree(resume, ignore_errors=True)
    return _Trainee(policy, optimizer, scheduler, ema, state.step)


def rank_seed(seed: int, rank: int) -> int:
    """Seed of the random draws (diffusion noise, crops) of rank ``rank`` of a run seeded ``seed``,
    set once its weights are built: each rank draws its own."""
    return seed * 1009 + rank


def _refuse_non_finite(loss: float, grad_norm: float, step: int, last_checkpoint: str | None) -> None:
    """Raise :class:`TrainingDiverged` before a NaN or infinite loss or gradient reaches the weights."""
    if math.isfinite(loss) and math.isfinite(grad_norm):
        return
    what, value = ("loss", loss) if not math.isfinite(loss) else ("gradient norm", grad_norm)
    raise TrainingDiverged(
        f"{what} became {value} at step {step}; stopped (last checkpoint: {last_checkpoint or 'none'})"
    )


def _write_checkpoint(
    job: TrainJob, trainee: _Trainee, state: TrainingState, work: Path, final: bool
) -> tuple[Path, str]:
    """Write ``<work>/checkpoints/step_<N>/`` (see :mod:`.checkpoints`); returns it and its artifact path."""
    artifact = checkpoint_artifact(state.step)
    folder = work / artifact
    shutil.rmtree(folder, ignore_errors=True)
    extra = {"step": state.step, "run_id": job.run_id, "store": job.store}
    checkpoints.write_policy(folder, trainee.policy, trainee.ema, job.preset, extra, final)
    save_state(folder / checkpoints.TRAINING_STATE_DIR, state, trainee.optimizer)
    return folder, artifact


def _drop_older(latest: Path) -> None:
    """Keep only the newest checkpoint on local disk; MLflow keeps them all."""
    for folder in latest.parent.iterdir():
        if folder != latest and folder.name.startswith("step_"):
            shutil.rmtree(folder, ignore_errors=True)


def _mean_across_ranks(value: Tensor, world_size: int) -> float:
    if world_size > 1:
        import torch.distributed as dist

        value = value.clone()
        dist.all_reduce(value)
        value /= world_size
    return float(value)


def _check_ranks_agree(policy: Policy, step: int) -> None:
    """Raise :class:`TrainingDiverged` unless every rank holds the same weights (DDP keeps them so)."""
    import torch.distributed as dist

    total = torch.stack([p.detach().double().sum() for p in policy.parameters()]).sum().reshape(1)
    low, high = total.clone(), total.clone()
    dist.all_reduce(low, op=dist.ReduceOp.MIN)
    dist.all_reduce(high, op=dist.ReduceOp.MAX)
    if not torch.isclose(low, high, rtol=1e-6, atol=1e-6):
        raise TrainingDiverged(f"the workers' weights differ at step {step} (sums {float(low)} to {float(high)})")


def _to_device(batch: Any, device: torch.device) -> Any:
    if isinstance(batch, Tensor):
        return batch.to(device, non_blocking=True)
    if isinstance(batch, dict):
        return {k: _to_device(v, device) for k, v in batch.items()}
    return batch


def print_parameter_counts(preset: str, policy_name: str, counts: dict[str, int]) -> None:
    """One line on stderr: the preset, its policy and how many parameters it has and trains."""
    print(
        f"{preset}: {policy_name} policy, {counts['parameters']:,} parameters "
        f"({counts['trainable_parameters']:,} trainable)",
        file=sys.stderr,
    )
