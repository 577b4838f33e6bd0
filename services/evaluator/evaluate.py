"""``doorpass eval``: score checkpoints in closed-loop simulation on Ray, logged to their run.

Episodes run on :class:`~doorpass.services.evaluator.workers.EvaluationWorker` actors (``--workers``
of them, local Ray by default or a cluster by address); each checkpoint's figures are logged at
its training step (:mod:`.records`). Progress (episodes done, passed, time left) goes to stderr
(:mod:`doorpass.progress`).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from doorpass.errors import DoorpassError
from doorpass.layout import CAMERAS, STATE_NAMES
from doorpass.progress import ProgressMeter
from doorpass.services.evaluator.records import EvaluationRecorder, evaluation_key, figures
from doorpass.services.evaluator.sources import (
    Checkpoint,
    EvaluationError,
    check_seed_disjoint,
    complete_steps,
    fetch_model,
    fetch_run_checkpoint,
    get_run,
    select_steps,
)
from doorpass.sim.config import SCENARIOS
from doorpass.tracking import resolve_tracking_uri

@dataclass(frozen=True)
class EpisodePlan:
    """How the episodes of one (checkpoint, scenario) are run."""

    episodes: int
    seed: int
    preset: str
    scenario: str
    denoise_steps: int | None
    workers: int
    videos: bool
    overrides: tuple[str, ...] = ()

    @property
    def key(self) -> str:
        """What names this evaluation's records (:func:`.records.evaluation_key`)."""
        return evaluation_key(self.preset, self.scenario, self.denoise_steps, self.seed)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Handler of ``doorpass eval``; returns the summary."""
    from doorpass.cluster import cluster_address, ray_cluster

    if args.scenario not in SCENARIOS:
        raise EvaluationError(f"unknown scenario '{args.scenario}' (known: {', '.join(SCENARIOS)})")
    tracking_uri = resolve_tracking_uri(args.tracking_uri)
    sweep = args.denoise_steps or [None]
    plans = [
        EpisodePlan(
            episodes=args.episodes,
            seed=args.seed,
            preset=args.preset,
            scenario=args.scenario,
            denoise_steps=steps,
            workers=args.workers,
            videos=args.videos,
            overrides=tuple(args.overrides),
        )
        for steps in sweep
    ]
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="doorpass-eval-") as scratch:
        checkpoints, run_id = _checkpoints(args, tracking_uri, args.seed, Path(scratch))
        recorder = EvaluationRecorder(tracking_uri, run_id) if run_id is not None else None
        results = []
        with ray_cluster(cluster_address(args.ray_address), num_cpus=args.workers):
            for checkpoint in checkpoints:
                rows = []
                for plan in plans:
                    outcomes, videos = run_episodes(checkpoint, plan)
                    if recorder is not None and checkpoint.step is not None:
                        result = recorder.record(checkpoint.step, plan.key, plan.seed, outcomes, videos)
                    else:
                        result = figures(outcomes)
                    rows.append({"checkpoint": checkpoint.label, "step": checkpoint.step, "denoise_steps": plan.denoise_steps, **result})
                if len(plans) > 1 and recorder is not None and checkpoint.step is not None:
                    recorder.record_sweep(checkpoint.step, evaluation_key(args.preset, args.scenario, None, args.seed), rows)
                results.extend(rows)
    return _summary(results, plans[0], run_id, args.model, tracking_uri, time.perf_counter() - started)


def _checkpoints(
    args: argparse.Namespace, tracking_uri: str, seed: int, scratch: Path
) -> tuple[list[Checkpoint], str | None]:
    """The checkpoints to score (downloaded), and the run to log to (``None`` for ``--model``)."""
    if args.model is not None:
        checkpoint, source_run = fetch_model(tracking_uri, args.model, scratch)
        if source_run is not None:
            check_seed_disjoint(get_run(tracking_uri, source_run), seed)
        check_policy_fits(checkpoint, args.preset, tuple(args.overrides), args.denoise_steps)
        return [checkpoint], None
    run = get_run(tracking_uri, args.run)
    check_seed_disjoint(run, seed)
    steps = select_steps(run, complete_steps(tracking_uri, run), args.checkpoint)
    checkpoints = [fetch_run_checkpoint(tracking_uri, args.run, step, scratch) for step in steps]
    for checkpoint in checkpoints:
        check_policy_fits(checkpoint, args.preset, tuple(args.overrides), args.denoise_steps)
    return checkpoints, args.run


def check_policy_fits(
    checkpoint: Checkpoint, preset: str, overrides: tuple[str, ...], denoise_steps: list[int] | None = None
) -> None:
    """Refuse a checkpoint (or deployment artifact) that does not load, whose cameras and image size
    the preset lacks, or that cannot sample with ``denoise_steps``."""
    from doorpass.policy.checkpoint import CheckpointError
    from doorpass.runtime.adapter import PolicyFitError, check_fits
    from doorpass.runtime.deployment import DeploymentError, deployment_config, is_deployment
    from doorpass.runtime.loading import inference_config
    from doorpass.sim.config import load_sim_config

    config_of = deployment_config if is_deployment(checkpoint.folder) else inference_config
    try:
        config = config_of(checkpoint.folder)
        for steps in denoise_steps or []:
            config_of(checkpoint.folder, steps)
    except (CheckpointError, DeploymentError) as error:
        raise EvaluationError(f"{checkpoint.label}: {error}") from None
    images = load_sim_config(preset, overrides).images
    try:
        check_fits(config, {c: (images.height, images.width, 3) for c in CAMERAS}, len(STATE_NAMES))
    except PolicyFitError as error:
        raise EvaluationError(f"{checkpoint.label} does not fit sim preset '{preset}': {error}") from None


def run_episodes(
    checkpoint: Checkpoint, plan: EpisodePlan, should_stop: Callable[[], bool] = lambda: False
) -> tuple[list[dict[str, Any]], dict[str, bytes]]:
    """Play ``plan.episodes`` episodes of ``checkpoint`` on ``plan.workers`` Ray actors.

    Returns the outcomes in episode order and, with ``plan.videos``, the first success's and the
    first failure's videos (``{"success": mp4, "failure": mp4}``). When ``should_stop()`` turns
    true no new episode starts; those in flight finish, and :class:`EvaluationStopped` is raised.
    """
    import ray

    from doorpass.services.evaluator.workers import EvaluationWorker, read_checkpoint_files
    from doorpass.sim.config import load_sim_config

    sim_config = load_sim_config(plan.preset, plan.overrides)
    files = ray.put(read_checkpoint_files(checkpoint.folder))
    workers = [
        EvaluationWorker.remote(files, sim_config, plan.preset, plan.scenario, plan.denoise_steps)
        for _ in range(min(plan.workers, plan.episodes))
    ]
    label = f"{checkpoint.label} {plan.scenario}" + (f" ddim {plan.denoise_steps}" if plan.denoise_steps else "")
    outcomes: dict[int, dict[str, Any]] = {}
    videos: dict[int, bytes] = {}
    queue = list(range(plan.episodes))
    pending: dict[Any, tuple[Any, int]] = {}
    meter = ProgressMeter(f"eval {label}", plan.episodes, "episodes")
    try:
        for worker in workers:
            if queue:
                index = queue.pop(0)
                pending[worker.run.remote(plan.seed, index, plan.videos)] = (worker, index)
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            worker, index = pending.pop(ready[0])
            try:
                outcome, video = ray.get(ready[0])
            except ray.exceptions.RayError as error:
                raise EvaluationError(f"{label}: episode {index} failed: {_cause(error)}") from None
            outcomes[index] = outcome
            if video is not None:
                videos[index] = video
            meter.advance(note=f"{sum(o['success'] for o in outcomes.values())} passed")
            if queue and not should_stop():
                next_index = queue.pop(0)
                pending[worker.run.remote(plan.seed, next_index, plan.videos)] = (worker, next_index)
    finally:
        meter.close()
        ray.wait([worker.close.remote() for worker in workers], num_returns=len(workers), timeout=10)
        for worker in workers:  # closed (their scratch folders gone) or, past the timeout, ended anyway
            ray.kill(worker)
    if len(outcomes) < plan.episodes:
        raise EvaluationStopped(f"{label}: stopped after {len(outcomes)} of {plan.episodes} episodes")
    ordered = [outcomes[i] for i in range(plan.episodes)]
    return ordered, _chosen_videos(ordered, videos)


class EvaluationStopped(DoorpassError):
    """The evaluation was asked to stop before all its episodes ran; nothing was recorded."""


def _chosen_videos(outcomes: list[dict[str, Any]], videos: dict[int, bytes]) -> dict[str, bytes]:
    chosen = {}
    for name, wanted in (("success", True), ("failure", False)):
        first = next((o["index"] for o in outcomes if o["success"] is wanted and o["index"] in videos), None)
        if first is not None:
            chosen[name] = videos[first]
    return chosen


def _cause(error: BaseException) -> str:
    cause = getattr(error, "cause", None) or error
    text = str(cause).strip()
    return f"{type(cause).__name__}: {text.splitlines()[-1] if text else ''}"


def _summary(
    results: list[dict[str, Any]],
    plan: EpisodePlan,
    run_id: str | None,
    model: str | None,
    tracking_uri: str,
    seconds: float,
) -> dict[str, Any]:
    episodes = sum(r["episodes"] for r in results)
    successes = sum(r["successes"] for r in results)
    best = max(results, key=lambda r: (r["success_rate"], r["step"] or 0))
    return {
        "episodes": episodes,
        "successes": successes,
        "success_rate": successes / episodes if episodes else 0.0,
        "run_id": run_id,
        "model_uri": model,
        "checkpoints": results,
        "best_checkpoint": best["checkpoint"],
        "best_success_rate": best["success_rate"],
        "seed": plan.seed,
        "preset": plan.preset,
        "scenario": plan.scenario,
        "tracking_uri": tracking_uri,
        "seconds": seconds,
    }
