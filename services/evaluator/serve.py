"""``doorpass evaluator serve``: watch an MLflow experiment and score every new checkpoint once.

What has been scored is kept in MLflow itself, as one tag per (checkpoint, scenario) on the run
(:func:`doorpass.services.evaluator.records.scored_tag`), so a restarted evaluator, or a second
one on another machine, scores nothing twice. Before scoring, an evaluator claims the checkpoint
with that tag and reads it back; a claim older than :data:`CLAIM_EXPIRY_S` (its evaluator died) is
taken over. A checkpoint that cannot be scored (it does not load, does not fit the preset, or the
seed overlaps the training data) gets an ``error`` record and the service goes on. SIGTERM or
SIGINT stops it between episodes: the episodes in flight finish, the unfinished evaluation is
released (its claim removed, nothing logged), and the service exits cleanly.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from doorpass.errors import DoorpassError
from doorpass.services.evaluator.evaluate import EpisodePlan, EvaluationStopped, check_policy_fits, run_episodes
from doorpass.services.evaluator.records import EvaluationRecorder, evaluation_key, scored_tag
from doorpass.services.evaluator.sources import (
    EvaluationError,
    check_seed_disjoint,
    complete_steps,
    fetch_run_checkpoint,
    get_run,
)
from doorpass.sim.config import SCENARIOS
from doorpass.tracking import EXPERIMENT_DEFAULT, TrackingError, client, first_line, resolve_tracking_uri

CLAIM_EXPIRY_S = 6 * 3600.0
"""A claim older than this is taken to belong to an evaluator that died, and is taken over."""


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Handler of ``doorpass evaluator serve``; returns the summary when it stops."""
    from doorpass.cluster import cluster_address, ray_cluster

    unknown = [s for s in args.scenarios if s not in SCENARIOS]
    if unknown:
        raise EvaluationError(f"unknown scenario '{unknown[0]}' (known: {', '.join(SCENARIOS)})")
    tracking_uri = resolve_tracking_uri(args.tracking_uri)
    experiment = args.experiment or os.environ.get("MLFLOW_EXPERIMENT_NAME", EXPERIMENT_DEFAULT)
    stop = threading.Event()
    me = f"{socket.gethostname()}:{os.getpid()}"
    counts = {"scored": 0, "errors": 0, "released": 0}
    results: list[dict[str, Any]] = []
    started = time.perf_counter()
    with ray_cluster(cluster_address(args.ray_address), num_cpus=args.workers):
        for signum in (signal.SIGTERM, signal.SIGINT):  # after Ray's start: its own handler aborts
            signal.signal(signum, lambda *_: stop.set())
        while not stop.is_set():
            for run_id, step, scenario in waiting(tracking_uri, experiment, args.preset, args.scenarios, args.seed):
                if stop.is_set():
                    break
                plan = EpisodePlan(
                    args.episodes, args.seed, args.preset, scenario, None, args.workers, args.videos, tuple(args.overrides)
                )
                outcome = score_once(tracking_uri, run_id, step, plan, me, stop)
                counts[outcome["status"]] = counts.get(outcome["status"], 0) + 1
                if outcome["status"] != "skipped":
                    results.append({"run_id": run_id, "step": step, "scenario": scenario, **outcome})
            if args.once:
                break
            stop.wait(args.every)
    episodes = sum(r.get("episodes", 0) for r in results if r["status"] == "scored")
    successes = sum(r.get("successes", 0) for r in results if r["status"] == "scored")
    return {
        **counts,
        "episodes": episodes,
        "successes": successes,
        "success_rate": successes / episodes if episodes else 0.0,
        "experiment": experiment,
        "evaluations": results,
        "seconds": time.perf_counter() - started,
    }


def waiting(
    tracking_uri: str, experiment: str, preset: str, scenarios: list[str], seed: int
) -> Iterator[tuple[str, int, str]]:
    """(run id, step, scenario) of every complete checkpoint in ``experiment`` not yet scored on
    ``seed`` (or whose claim expired), oldest run and step first."""
    mlflow_client = client(tracking_uri)
    try:
        found = mlflow_client.get_experiment_by_name(experiment)
        runs = [] if found is None else mlflow_client.search_runs([found.experiment_id], order_by=["attributes.start_time ASC"])
    except Exception as error:
        raise TrackingError(f"MLflow at {tracking_uri} failed: {first_line(error)}") from None
    now = time.time()
    for run in runs:
        for step in complete_steps(tracking_uri, run):
            for scenario in scenarios:
                text = run.data.tags.get(scored_tag(evaluation_key(preset, scenario, None, seed), step))
                if text is None or _claim_expired(json.loads(text), now):
                    yield run.info.run_id, step, scenario


def _claim_expired(record: dict[str, Any], now: float) -> bool:
    """Whether ``record`` is a claim whose evaluator is taken to have died."""
    return record.get("status") == "claimed" and now - float(record.get("at", 0)) > CLAIM_EXPIRY_S


def score_once(tracking_uri: str, run_id: str, step: int, plan: EpisodePlan, me: str, stop: threading.Event) -> dict[str, Any]:
    """Claim, score and record one (checkpoint, scenario); ``{"status": scored | errors | released | skipped, ...}``."""
    recorder = EvaluationRecorder(tracking_uri, run_id)
    tag = scored_tag(plan.key, step)
    current = recorder.tag(tag)
    if current is not None and not _claim_expired(current, time.time()):
        return {"status": "skipped"}
    recorder.set_tag(tag, {"status": "claimed", "by": me, "at": time.time()})
    if (recorder.tag(tag) or {}).get("by") != me:
        return {"status": "skipped"}  # another evaluator claimed it at the same moment
    label = f"run {run_id} step {step} {plan.scenario}"
    try:
        with tempfile.TemporaryDirectory(prefix="doorpass-serve-") as scratch:
            check_seed_disjoint(get_run(tracking_uri, run_id), plan.seed)
            checkpoint = fetch_run_checkpoint(tracking_uri, run_id, step, Path(scratch))
            check_policy_fits(checkpoint, plan.preset, plan.overrides)
            outcomes, videos = run_episodes(checkpoint, plan, should_stop=stop.is_set)
    except EvaluationStopped:
        recorder.delete_tag(tag)
        print(f"evaluator: stopped; {label} released unscored", file=sys.stderr)
        return {"status": "released"}
    except DoorpassError as error:
        recorder.set_tag(tag, {"status": "error", "error": str(error), "at": time.time()})
        print(f"evaluator: {label} could not be scored: {error}", file=sys.stderr)
        return {"status": "errors", "error": str(error)}
    result = recorder.record(step, plan.key, plan.seed, outcomes, videos)
    print(f"evaluator: {label}: {result['successes']}/{result['episodes']} passed", file=sys.stderr)
    return {"status": "scored", **result}
