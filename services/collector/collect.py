"""``doorpass collect``: expert rollouts as Ray tasks, written into one episode store.

Episode ``i`` of a collection is drawn from the collection seed and ``i`` alone, and named by them
in the store, so the same command gives the same episodes on any number of workers or machines,
and running it again completes what is missing and duplicates nothing. Rollouts run anywhere in
the cluster; their episodes come back through Ray's object store to this process, the single
writer, so only this machine needs the store's filesystem or object storage credentials
(``docs/cluster.md``, ``docs/store.md``); workers compress their episodes before sending them, so
the writer only writes files.
"""

from __future__ import annotations

import argparse
import functools
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from doorpass.data import EpisodeStore, StoreShapes, parse_key
from doorpass.data.store import Kind, WriteResult
from doorpass.errors import DoorpassError
from doorpass.progress import ProgressMeter

HELD_OUT_SCENARIOS: tuple[str, ...] = ("unseen_colors",)
"""Scenarios kept for evaluation: never collected as training data."""


class CollectionError(DoorpassError):
    """Some rollouts raised instead of returning an episode (finished episodes are kept)."""


@dataclass(frozen=True)
class CollectionRequest:
    """One collection: which episodes, how they are made, where they go."""

    store: str | Path
    """The store's directory or ``s3://bucket/prefix`` URL."""
    episodes: int
    """Collection size N: episodes 0 .. N-1."""
    workers: int
    """Rollouts running at once."""
    seed: int
    """Collection seed."""
    preset: str
    scenario: str
    sim_config: Any
    """The preset's ``SimConfig`` (with overrides), sent to every rollout."""
    shapes: StoreShapes


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Handler of ``doorpass collect``; returns the summary."""
    from doorpass.cluster import cluster_address, ray_cluster
    from doorpass.sim.config import SCENARIOS, load_sim_config

    usable = [s for s in SCENARIOS if s not in HELD_OUT_SCENARIOS]
    if args.scenario in HELD_OUT_SCENARIOS:
        raise CollectionError(
            f"scenario '{args.scenario}' is held out for evaluation (collections use: {', '.join(usable)})"
        )
    if args.scenario not in usable:
        raise CollectionError(f"unknown scenario '{args.scenario}' (collections use: {', '.join(usable)})")
    sim_config = load_sim_config(args.preset, args.overrides)
    request = CollectionRequest(
        store=args.store,
        episodes=args.episodes,
        workers=args.workers,
        seed=args.seed,
        preset=args.preset,
        scenario=args.scenario,
        sim_config=sim_config,
        shapes=StoreShapes.for_images(sim_config.images.height, sim_config.images.width),
    )
    # Refuse a wrong store, and find a finished collection, before spending seconds on Ray.
    existing = EpisodeStore.check_writable(request.store, request.shapes, request.preset)
    from doorpass.expert.action_noise import ActionNoiseConfig
    from doorpass.expert.rollout import run_episode

    rollout = run_episode
    if args.action_noise > 0:
        rollout = functools.partial(run_episode, action_noise=ActionNoiseConfig(scale=args.action_noise))
    if existing is not None:
        if not missing_indices(existing, request.seed, request.episodes):
            return {**collect(request, rollout), "action_noise": args.action_noise}
    with ray_cluster(cluster_address(args.ray_address), num_cpus=args.workers):
        return {**collect(request, rollout), "action_noise": args.action_noise}


def missing_indices(store: EpisodeStore, seed: int, episodes: int) -> list[int]:
    """Indices 0 .. episodes-1 of collection ``seed`` not yet in the store (kept or failed)."""
    present = set(_committed_indices(store, seed, "success")) | set(_committed_indices(store, seed, "failed"))
    return [index for index in range(episodes) if index not in present]


def _committed_indices(store: EpisodeStore, seed: int, kind: Kind) -> list[int]:
    """Indices of the committed episodes of ``kind`` of collection ``seed``."""
    return [index for collection_seed, index in map(parse_key, store.keys(kind)) if collection_seed == seed]


def collect(request: CollectionRequest, rollout: Any) -> dict[str, Any]:
    """Run the missing episodes of ``request`` with ``rollout`` on the joined Ray; the summary.

    ``rollout`` has the signature of :func:`doorpass.expert.rollout.run_episode`.
    """
    started = time.perf_counter()
    store = EpisodeStore.open_for_writing(request.store, request.shapes, request.preset)
    todo = missing_indices(store, request.seed, request.episodes)
    written: list[WriteResult] = []
    rollout_seconds = 0.0
    nodes: set[str] = set()
    errors: list[str] = []
    already = request.episodes - len(todo)
    with ProgressMeter("collect", request.episodes, "episodes", initial=already) as meter:
        for result, collection in _run_and_write(request, rollout, todo, store, errors):
            written.append(result)
            rollout_seconds += collection["rollout_seconds"]
            nodes.add(collection["node_id"])
            meter.advance(note=f"{sum(r.success for r in written)} successful")
    seconds = time.perf_counter() - started
    if errors:
        raise CollectionError(
            f"{len(errors)} of {len(todo)} rollouts raised (first: {errors[0]}); "
            f"{sum(r.committed for r in written)} finished episodes are in {request.store}, rerun to retry"
        )
    return _summary(request, store, written, len(todo), seconds, rollout_seconds, nodes)


def _run_and_write(
    request: CollectionRequest, rollout: Any, todo: list[int], store: EpisodeStore, errors: list[str]
) -> Iterator[tuple[WriteResult, dict[str, Any]]]:
    """Keep ``request.workers`` rollouts in flight; write each episode as it arrives.

    Appends a line to ``errors`` per rollout that raised; a store error cancels the rest.
    """
    if not todo:
        return
    import ray

    from doorpass.services.collector.rollouts import rollout_task

    config_ref = ray.put(request.sim_config)
    queue = list(reversed(todo))
    pending: dict[Any, int] = {}

    def submit() -> None:
        while queue and len(pending) < request.workers:
            index = queue.pop()
            ref = rollout_task.remote(rollout, config_ref, request.preset, request.scenario, request.seed, index)
            pending[ref] = index

    submit()
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            index = pending.pop(ready[0])
            try:
                packed, collection = ray.get(ready[0])
            except ray.exceptions.RayError as error:  # the rollout raised, or died past its retries
                errors.append(f"episode {index}: {_one_line(error)}")
                submit()
                continue
            submit()  # start the next rollout before spending time on the write
            result = store.commit(packed)
            yield result, collection
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)


def _summary(
    request: CollectionRequest,
    store: EpisodeStore,
    written: list[WriteResult],
    ran: int,
    seconds: float,
    rollout_seconds: float,
    nodes: set[str],
) -> dict[str, Any]:
    committed = [r for r in written if r.committed]
    raw = sum(r.raw_bytes for r in committed)
    stored = sum(r.stored_bytes for r in committed)
    kinds: tuple[Kind, ...] = ("success", "failed")
    ours = {kind: [i for i in _committed_indices(store, request.seed, kind) if i < request.episodes] for kind in kinds}
    successes = len(ours["success"])
    in_store = successes + len(ours["failed"])
    return {
        "episodes": in_store,
        "successes": successes,
        "failed": len(ours["failed"]),
        "success_rate": successes / in_store if in_store else 0.0,
        "written": len(committed),
        "written_successes": sum(r.success for r in committed),
        "written_failed": sum(not r.success for r in committed),
        "already_present": request.episodes - ran,
        "steps": sum(r.steps for r in committed),
        "bytes": stored,
        "compression_ratio": raw / stored if stored else None,
        "episodes_per_minute": 60.0 * len(committed) / seconds if seconds > 0 else 0.0,
        # Store cost per rollout second: packing (in the workers) and committing (in this writer).
        "pack_fraction": sum(r.pack_seconds for r in written) / rollout_seconds if rollout_seconds else None,
        "commit_fraction": sum(r.commit_seconds for r in written) / rollout_seconds if rollout_seconds else None,
        "nodes": len(nodes),
        "workers": request.workers,
        "seed": request.seed,
        "preset": request.preset,
        "scenario": request.scenario,
        "store": str(request.store),
        "fingerprint": store.fingerprint(),
        "seconds": seconds,
    }


def _one_line(error: BaseException) -> str:
    """``Type: message`` of what a rollout raised (its traceback's last line)."""
    cause = getattr(error, "cause", None) or error
    text = str(cause).strip()
    return f"{type(cause).__name__}: {text.splitlines()[-1] if text else ''}"
