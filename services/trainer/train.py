"""``doorpass train``: resolve the preset, find or start the command's MLflow run, train, summarize.

Rerunning the same command continues the same run from its last checkpoint; any failure after the
run exists marks it FAILED with the one-line reason as the tag ``doorpass.train.error``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from doorpass.cluster import check_reachable, cluster_address
from doorpass.commandline import ArgumentError
from doorpass.config import config_to_dict
from doorpass.data.location import store_location
from doorpass.errors import DoorpassError
from doorpass.policy.normalize import stats_to_json
from doorpass.services.trainer import tracking
from doorpass.tracking import LAST_CHECKPOINT_TAG, resolve_tracking_uri, work_dir
from doorpass.services.trainer.config import load_train_config, resolve_policy_config
from doorpass.services.trainer.data import (
    EpisodeSet,
    dataset_tags,
    normalization_stats,
    select_episodes,
    training_windows,
)
from doorpass.services.trainer.loop import Progress, TrainJob


def run(args: argparse.Namespace) -> dict[str, Any]:
    started = time.perf_counter()
    if args.lora_rank is not None and args.init_from is None:
        raise ArgumentError("doorpass train: --lora-rank needs --init-from (the model whose adapters to train)")
    config = load_train_config(args.config, [*_flag_overrides(args), *args.overrides])
    policy_config = resolve_policy_config(config)
    ray_address = cluster_address(args.ray_address) if args.workers > 1 else None
    if ray_address:
        check_reachable(ray_address)  # before a run is made and the store is read, not after
    tracking_uri = resolve_tracking_uri(args.tracking_uri)
    store = store_location(args.store)  # an absolute path, or the s3:// URL as given
    init_from = args.init_from
    if init_from is not None and Path(init_from).expanduser().exists():
        init_from = str(Path(init_from).expanduser().resolve())  # every Ray worker has its own cwd
    identity = tracking.identity(
        {
            "store": store,
            "preset": args.config,
            "config": config_to_dict(config),
            "init_from": init_from,
            "lora_rank": args.lora_rank,
            "workers": args.workers,
            "run_name": args.run_name,
        }
    )
    run_info, resumed = tracking.find_or_create_run(
        tracking_uri,
        identity,
        args.run_name or f"{args.config}-{identity[:8]}",
        tags={
            "doorpass.train.preset": args.config,
            "doorpass.train.policy": policy_config.name,
            "mlflow.source.name": "doorpass train",
        },
    )
    run_id = run_info.info.run_id
    logger = tracking.RunLogger(tracking_uri, run_id, config.log_every)
    try:
        episodes = select_episodes(store, config)
        windows = training_windows(store, episodes.keys, policy_config)
        logger.set_tags(dataset_tags(episodes))
        logger.log_dataset(str(episodes.store), episodes.fingerprint, len(episodes.keys), episodes.steps)
        logger.log_params(
            tracking.flatten(
                {
                    "train": config_to_dict(config),
                    "policy": {"type": policy_config.name, **config_to_dict(policy_config)},
                    "preset": args.config,
                    "init_from": init_from,
                    "lora_rank": args.lora_rank,
                    "workers": args.workers,
                }
            )
        )
        job = TrainJob(
            preset=args.config,
            config=config_to_dict(config),
            store=store,
            episode_keys=list(episodes.keys),
            stats=stats_to_json(normalization_stats(windows, episodes)),
            tracking_uri=tracking_uri,
            run_id=run_id,
            identity=identity,
            work_dir=str((work_dir() / "train" / identity).resolve()),
            resume_checkpoint=run_info.data.tags.get(LAST_CHECKPOINT_TAG) if resumed else None,
            init_from=init_from,
            lora_rank=args.lora_rank,
        )
        result = _train(job, args)
    except DoorpassError as error:
        logger.finish("FAILED", str(error))
        raise
    except KeyboardInterrupt:
        logger.finish("KILLED", "interrupted")
        raise
    except BaseException as error:
        logger.finish("FAILED", f"{type(error).__name__}: {error}")
        raise
    logger.finish("FINISHED")
    summary = _summary(result, run_info.info, resumed, episodes, time.perf_counter() - started)
    if args.lora_rank is not None and result.checkpoint:
        summary["merged_checkpoint_uri"] = f"runs:/{run_id}/{result.checkpoint}/merged"
    return summary


def _flag_overrides(args: argparse.Namespace) -> list[str]:
    """The dedicated flags as ``--set`` overrides (they win over the preset, ``--set`` over them)."""
    flags = {
        "steps": args.steps,
        "batch_size": args.batch_size,
        "seed": args.seed,
        "checkpoint_every": args.checkpoint_every,
    }
    return [f"{key}={value}" for key, value in flags.items() if value is not None]


def _train(job: TrainJob, args: argparse.Namespace) -> Progress:
    if args.workers > 1:
        from doorpass.services.trainer.distributed import run_distributed

        return run_distributed(job, args.workers, args.ray_address)
    from doorpass.services.trainer.loop import run_training

    return run_training(job)


def _summary(result: Progress, run_info: Any, resumed: bool, episodes: EpisodeSet, seconds: float) -> dict[str, Any]:
    """``run_info``: the run's :class:`mlflow.entities.RunInfo`."""
    run_id = run_info.run_id
    summary: dict[str, Any] = {
        "run_id": run_id,
        "experiment_id": run_info.experiment_id,
        "store": str(episodes.store),
        "episodes": len(episodes.keys),
        "fingerprint": episodes.fingerprint,
        "steps": result.steps,
        "start_step": result.start_step,
        "resumed": resumed,
        "final_loss": result.final_loss,
        "parameters": result.parameters,
        "trainable_parameters": result.trainable_parameters,
        "checkpoint": result.checkpoint_dir,
        "checkpoint_uri": f"runs:/{run_id}/{result.checkpoint}/policy" if result.checkpoint else None,
        "seconds": round(seconds, 3),
    }
    summary["model_uri"] = summary["checkpoint_uri"]
    return summary

