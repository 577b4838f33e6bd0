"""``doorpass promote``: a run's checkpoint becomes a registered, scored deployment; the alias moves on success.

1. Every input is checked before MLflow is touched: the name and alias, the run, its checkpoint,
   the evaluation seed (apart from the run's collection seeds), the sim preset, the store.
2. The checkpoint is exported (:func:`doorpass.runtime.export.export_deployment`; ``int8`` is
   calibrated on the run's training store), logged to the run under ``deployments/`` and
   registered as a new version of the model ``--name``.
3. That version, downloaded back from the registry, is scored in simulation on Ray exactly as
   ``doorpass eval --model models:/NAME/VERSION`` scores it.
4. Its figures go on the version (tags ``doorpass.promote.*`` and the description); the alias
   moves to it only if its success rate reaches ``--min-success``. Below the gate the version stays
   registered, tagged as failing, the alias stays where it was, and the command exits non-zero.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import tempfile
import time
from pathlib import Path
from typing import Any

from doorpass.data.location import is_object_url
from doorpass.errors import RefusedError
from doorpass.services.evaluator.evaluate import EpisodePlan, check_policy_fits, run_episodes
from doorpass.services.evaluator.records import figures
from doorpass.services.evaluator.sources import (
    EvaluationError,
    check_seed_disjoint,
    complete_steps,
    fetch_model,
    fetch_run_checkpoint,
    get_run,
    select_steps,
)
from doorpass.sim.config import SCENARIOS
from doorpass.tracking import DATASET_STORE_TAG, client, first_line, resolve_tracking_uri

DEPLOYMENTS_DIR = "deployments"
"""Run artifact folder of the deployments promoted from a run's checkpoints."""
TAG_PREFIX = "doorpass.promote."
"""Prefix of the model version tags promotion writes."""
_MODEL_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
_ALIAS = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,63}$")
_VERSION_LIKE = re.compile(r"^[vV]\d+$")


class PromotionError(EvaluationError):
    """A promotion's input is wrong (name, alias, run, checkpoint, store) or its registry step failed."""


class GateError(RefusedError):
    """The registered version's success rate is below the gate: the alias did not move."""


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Handler of ``doorpass promote``; returns the summary (raises :class:`GateError` below the gate)."""
    from doorpass.cluster import cluster_address, ray_cluster
    from doorpass.runtime.export import Calibration, export_deployment

    started = time.perf_counter()
    check_model_name(args.name)
    check_alias(args.alias)
    if args.scenario not in SCENARIOS:
        raise PromotionError(f"unknown scenario '{args.scenario}' (known: {', '.join(SCENARIOS)})")
    if args.checkpoint == "all":
        raise PromotionError("--checkpoint all: promotion takes one checkpoint (a step, latest or best)")
    tracking_uri = resolve_tracking_uri(args.tracking_uri)
    training_run = get_run(tracking_uri, args.run)
    check_seed_disjoint(training_run, args.seed)
    step = select_steps(training_run, complete_steps(tracking_uri, training_run), args.checkpoint)[0]
    store = _calibration_store(training_run, args.store, args.quantize)
    plan = EpisodePlan(
        episodes=args.episodes, seed=args.seed, preset=args.preset, scenario=args.scenario, denoise_steps=None,
        workers=args.workers, videos=False, overrides=tuple(args.overrides),
    )  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="doorpass-promote-") as scratch_name:
        scratch = Path(scratch_name)
        checkpoint = fetch_run_checkpoint(tracking_uri, args.run, step, scratch)
        check_policy_fits(checkpoint, args.preset, plan.overrides)
        calibration = Calibration(store) if store is not None else None
        deployment = export_deployment(
            checkpoint.folder, scratch / "deployment", args.quantize, calibration,
            source={"run_id": args.run, "step": step},
        )  # fmt: skip
        registry = client(tracking_uri)
        previous = _alias_version(registry, args.name, args.alias)
        artifact_path = _free_artifact_path(registry, args.run, f"step_{step:08d}-{args.quantize}")
        version = _register(registry, args.name, args.run, artifact_path, deployment.path)
        model_uri = f"models:/{args.name}/{version}"
        try:
            with ray_cluster(cluster_address(args.ray_address), num_cpus=args.workers):
                registered, _ = fetch_model(tracking_uri, model_uri, scratch / "registered")
                outcomes, _ = run_episodes(registered, plan)
        except BaseException as error:
            with contextlib.suppress(Exception):  # the evaluation's own error is the one to report
                _tag(registry, args.name, version, {"gate": "error", "error": first_line(error)[:500]})
            raise
    result = figures(outcomes)
    promoted = result["success_rate"] >= args.min_success
    record = {
        "precision": args.quantize,
        "source_run": args.run,
        "source_step": step,
        "episodes": result["episodes"],
        "successes": result["successes"],
        "success_rate": result["success_rate"],
        "seed": args.seed,
        "sim_preset": args.preset,
        "scenario": args.scenario,
        "chunk_latency_p50_ms": result["chunk_latency_p50_ms"],
        "chunk_latency_p99_ms": result["chunk_latency_p99_ms"],
        "min_success": args.min_success,
        "gate": "passed" if promoted else "failed",
    }
    if deployment.agreement is not None:
        record["max_abs_error"] = deployment.agreement["max_abs_error"]
        record["mean_abs_error"] = deployment.agreement["mean_abs_error"]
    description = _description(record, args.alias, promoted, previous)
    try:
        _tag(registry, args.name, version, record)
        registry.update_model_version(args.name, version, description=description)
        if promoted:
            registry.set_registered_model_alias(args.name, args.alias, version)
    except Exception as error:  # MLflow raises several types (connection, REST, sqlalchemy)
        raise PromotionError(f"MLflow at {tracking_uri} failed: {first_line(error)}") from None
    summary = {
        "episodes": result["episodes"],
        "successes": result["successes"],
        "success_rate": result["success_rate"],
        "run_id": args.run,
        "model_uri": model_uri,
        "name": args.name,
        "version": version,
        "alias": args.alias,
        "promoted": promoted,
        "previous_version": previous,
        "precision": args.quantize,
        "checkpoint_step": step,
        "artifact_path": artifact_path,
        "min_success": args.min_success,
        "seed": args.seed,
        "chunk_latency_p50_ms": result["chunk_latency_p50_ms"],
        "chunk_latency_p99_ms": result["chunk_latency_p99_ms"],
        "agreement": deployment.agreement,
        "tracking_uri": tracking_uri,
        "seconds": round(time.perf_counter() - started, 3),
    }
    if not promoted:
        raise GateError(description, summary)
    return summary


def check_model_name(name: str) -> None:
    """Refuse a registered model name other than 1-128 letters, digits, ``.``, ``_``, ``-``
    starting with a letter or digit (names that fit a zenoh key and a URI unquoted)."""
    if not _MODEL_NAME.match(name):
        raise PromotionError(
            f"--name {name!r}: a model name is 1-128 letters, digits, '.', '_' or '-', starting with a letter or digit"
        )


def check_alias(alias: str) -> None:
    """Refuse an alias MLflow would refuse or misread: not 1-64 letters, digits, ``_``, ``-``
    starting with a letter, ``latest`` (reserved) or version-like (``v3``)."""
    if not _ALIAS.match(alias) or alias.lower() == "latest" or _VERSION_LIKE.match(alias):
        raise PromotionError(
            f"--alias {alias!r}: an alias is 1-64 letters, digits, '_' or '-', starting with a letter, "
            "and neither 'latest' nor a version like 'v3'"
        )


def _calibration_store(training_run: Any, flag: str | None, precision: str) -> str | Path | None:
    """The store int8 calibrates on (``--store``, else the run's training store), also used to check
    any artifact against PyTorch; ``None`` for the other precisions when the run's store is gone."""
    text = flag or training_run.data.tags.get(DATASET_STORE_TAG)
    if text and is_object_url(text):
        return text  # opening it says what is wrong, if anything
    path = Path(text).expanduser() if text else None
    if path is not None and path.exists():
        return path
    if precision != "int8" and flag is None:
        return None
    if path is None:
        raise PromotionError(
            f"run {training_run.info.run_id} does not name its training store: give --store to calibrate int8"
        )
    raise PromotionError(f"calibration store {path} does not exist (give --store, or --quantize fp32)")


def _alias_version(registry: Any, name: str, alias: str) -> str | None:
    """The version ``alias`` of model ``name`` points to now, or ``None``."""
    try:
        return str(registry.get_model_version_by_alias(name, alias).version)
    except Exception:  # no such model, or no such alias on it
        return None


def _free_artifact_path(registry: Any, run_id: str, stem: str) -> str:
    """``deployments/<stem>``, or ``deployments/<stem>-<n>`` when earlier promotions took it."""
    try:
        taken = {Path(f.path).name for f in registry.list_artifacts(run_id, DEPLOYMENTS_DIR)}
    except Exception as error:  # MLflow raises several types (connection, REST, missing folder)
        raise PromotionError(f"cannot list the deployments of run {run_id}: {first_line(error)}") from None
    name, n = stem, 1
    while name in taken:
        n += 1
        name = f"{stem}-{n}"
    return f"{DEPLOYMENTS_DIR}/{name}"


def _register(registry: Any, name: str, run_id: str, artifact_path: str, folder: Path) -> str:
    """Log ``folder`` to the run at ``artifact_path`` and register it as a new version of ``name``
    (created on first use); returns the version number."""
    try:
        registry.log_artifacts(run_id, str(folder), artifact_path)
        if not registry.search_registered_models(filter_string=f"name = '{name}'"):
            registry.create_registered_model(name, description="doorpass deployments promoted by doorpass promote")
        version = registry.create_model_version(name, f"runs:/{run_id}/{artifact_path}", run_id=run_id)
    except Exception as error:  # MLflow raises several types (connection, REST, sqlalchemy)
        raise PromotionError(
            f"cannot register {artifact_path} of run {run_id} as '{name}': {first_line(error)}"
        ) from None
    return str(version.version)


def _tag(registry: Any, name: str, version: str, record: dict[str, Any]) -> None:
    for key, value in record.items():
        registry.set_model_version_tag(name, version, f"{TAG_PREFIX}{key}", "" if value is None else str(value))


def _description(record: dict[str, Any], alias: str, promoted: bool, previous: str | None) -> str:
    """One line of the version's figures and what became of the alias."""
    p50, p99 = record["chunk_latency_p50_ms"], record["chunk_latency_p99_ms"]
    latency = f"chunk latency p50 {p50:.1f} ms, p99 {p99:.1f} ms" if p50 is not None else "no chunk predicted"
    outcome = (
        f"alias '{alias}' moved here" if promoted
        else f"below the gate {record['min_success']:.2f}: alias '{alias}' left at "
        + (f"version {previous}" if previous else "no version")
    )  # fmt: skip
    return (
        f"{record['precision']} deployment of run {record['source_run']} step {record['source_step']}: "
        f"{record['successes']}/{record['episodes']} episodes passed (success rate {record['success_rate']:.2f}, "
        f"seed {record['seed']}, {record['sim_preset']} {record['scenario']}), {latency}; {outcome}"
    )
