"""What an evaluation scores: checkpoints of a training run, or one model named by a URI or folder.

A run's checkpoints follow the layout of :mod:`doorpass.tracking`; only those at or below the run's
last complete checkpoint step are offered, so a checkpoint still uploading is never read half.
Evaluation seeds must differ from the collection seeds of the run's training episodes (the run's
:data:`doorpass.tracking.COLLECTION_SEEDS_TAG`): scene seeds are drawn from (collection seed,
index), so disjoint collection seeds give disjoint scenes.
"""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from doorpass.errors import DoorpassError
from doorpass.seeding import EVALUATION_SEED_DEFAULT
from doorpass.tracking import (
    CHECKPOINTS_DIR,
    COLLECTION_SEEDS_TAG,
    LAST_STEP_TAG,
    POLICY_DIR,
    TrackingError,
    checkpoint_artifact,
    checkpoint_step,
    client,
    download_artifacts,
    first_line,
    model_version,
    resolve_policy_source,
)

_RUN_ID = re.compile(r"^[0-9a-f]{32}$")

BEST_STEP_TAG = "doorpass.eval.best_step"
"""Training step of the checkpoint with the highest success rate so far (primary scenario)."""


class EvaluationError(DoorpassError):
    """The run, model or checkpoint to evaluate does not exist or cannot be evaluated as asked."""


@dataclass(frozen=True)
class Checkpoint:
    """One policy checkpoint to score: where it comes from, and its local copy."""

    label: str
    """``step 3000`` for a run's checkpoint, else the URI or folder given."""
    folder: Path
    """Local folder holding ``policy.json``."""
    step: int | None = None
    """Training step of a run's checkpoint (the MLflow step its metrics are logged at)."""


def get_run(tracking_uri: str, run_id: str):
    """The MLflow run ``run_id``; :class:`EvaluationError` if there is none."""
    try:
        return client(tracking_uri).get_run(run_id)
    except Exception as error:  # MLflow raises several types for unknown runs and bad servers
        raise EvaluationError(f"no MLflow run '{run_id}' at {tracking_uri} ({first_line(error)})") from None


def complete_steps(tracking_uri: str, run: Any) -> list[int]:
    """Training steps of the run's complete checkpoints, ascending."""
    last = run.data.tags.get(LAST_STEP_TAG)
    if last is None:
        return []
    try:
        listed = client(tracking_uri).list_artifacts(run.info.run_id, CHECKPOINTS_DIR)
    except Exception as error:
        raise TrackingError(f"cannot list the checkpoints of run {run.info.run_id}: {first_line(error)}") from None
    steps = (checkpoint_step(f.path) for f in listed if f.is_dir)
    return sorted(s for s in steps if s is not None and s <= int(last))


def select_steps(run: Any, steps: list[int], selector: str) -> list[int]:
    """The steps ``selector`` names: ``latest``, ``all``, ``best`` (by earlier evaluations) or a step."""
    run_id = run.info.run_id
    if not steps:
        raise EvaluationError(f"run {run_id} has no checkpoint yet")
    if selector == "latest":
        return [steps[-1]]
    if selector == "all":
        return list(steps)
    if selector == "best":
        best = run.data.tags.get(BEST_STEP_TAG)
        if best is None:
            scored = sorted(
                key[len("eval/") : -len("/success_rate")]
                for key in run.data.metrics
                if key.startswith("eval/") and key.endswith("/success_rate")
            )
            elsewhere = f" (its evaluations so far, which do not choose it: {', '.join(scored)})" if scored else ""
            raise EvaluationError(
                f"run {run_id} has no evaluated checkpoint yet: --checkpoint best picks from nominal "
                f"evaluations on the paper preset at the default seed ({EVALUATION_SEED_DEFAULT}){elsewhere}; "
                "evaluate those or give a step"
            )
        return [int(best)]
    try:
        step = int(selector)
    except ValueError:
        raise EvaluationError(f"--checkpoint must be a step, latest, all or best; got '{selector}'") from None
    if step not in steps:
        raise EvaluationError(
            f"run {run_id} has no checkpoint at step {step} (it has: {', '.join(map(str, steps))})"
        )
    return [step]


def training_seeds(run: Any) -> list[int] | None:
    """Collection seeds of the run's training episodes, or ``None`` if the run does not say."""
    text = run.data.tags.get(COLLECTION_SEEDS_TAG)
    return None if text is None else [int(s) for s in json.loads(text)]


def check_seed_disjoint(run: Any, seed: int) -> None:
    """Refuse an evaluation seed that is a collection seed of the run's training data."""
    seeds = training_seeds(run)
    if seeds is not None and seed in seeds:
        raise EvaluationError(
            f"evaluation seed {seed} is a collection seed of the episodes run {run.info.run_id} trained on "
            f"({', '.join(map(str, seeds))}): its scenes overlap the training data; pick another --seed"
        )


def fetch_run_checkpoint(tracking_uri: str, run_id: str, step: int, scratch: Path) -> Checkpoint:
    """Download the policy checkpoint of ``step`` into ``scratch``."""
    destination = scratch / f"step_{step:08d}"
    shutil.rmtree(destination, ignore_errors=True)
    folder = download_artifacts(tracking_uri, run_id, f"{checkpoint_artifact(step)}/{POLICY_DIR}", destination)
    return Checkpoint(f"step {step}", folder, step)


def fetch_model(tracking_uri: str, source: str, scratch: Path) -> tuple[Checkpoint, str | None]:
    """The checkpoint ``--model`` names (:func:`doorpass.tracking.resolve_policy_source`) and the
    run it was trained in, where that is known (for the seed check)."""
    folder = resolve_policy_source(source, tracking_uri, scratch / "model", flag="--model")
    run_id = None
    if _RUN_ID.match(source.removeprefix("runs:/").split("/", 1)[0]):
        run_id = source.removeprefix("runs:/").split("/", 1)[0]
    elif source.startswith("models:/"):
        run_id = _model_version_run(tracking_uri, source)
    return Checkpoint(source, folder), run_id


def _model_version_run(tracking_uri: str, source: str) -> str | None:
    try:
        version = model_version(tracking_uri, source)
    except Exception:  # a URI the download resolved but the registry cannot describe
        return None
    return version.run_id or None
