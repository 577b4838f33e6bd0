"""MLflow as the services meet there: where the tracking server is, and how a run holds checkpoints.

The trainer writes, and the evaluator (and later the promoter) reads, this layout of a run:

* artifact ``checkpoints/step_<N:08d>/policy/``: the policy checkpoint of training step N
  (:mod:`doorpass.policy.checkpoint`), uploaded whole before the tags below move;
* tag :data:`LAST_CHECKPOINT_TAG`: the artifact path of the newest complete checkpoint, and
  :data:`LAST_STEP_TAG` its step: every checkpoint at or below that step is complete;
* tag :data:`COLLECTION_SEEDS_TAG`: the collection seeds of the training episodes (JSON list), so
  evaluations can keep to other seeds; tag :data:`DATASET_STORE_TAG`: the store they come from.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

from doorpass.errors import DoorpassError

EXPERIMENT_DEFAULT = "doorpass-train"
"""Experiment of training runs (and what the evaluator watches) unless ``$MLFLOW_EXPERIMENT_NAME``
names another."""
LAST_CHECKPOINT_TAG = "doorpass.train.last_checkpoint"
"""Artifact path of the newest complete checkpoint, set only after its upload finished."""
LAST_STEP_TAG = "doorpass.train.last_checkpoint_step"
COLLECTION_SEEDS_TAG = "doorpass.dataset.collection_seeds"
"""JSON list of the collection seeds of the episodes a run trains on."""
DATASET_STORE_TAG = "doorpass.dataset.store"
"""Absolute path of the store a run trains on (int8 promotion calibrates on it)."""
CHECKPOINTS_DIR = "checkpoints"
POLICY_DIR = "policy"
_CHECKPOINT_NAME = re.compile(r"^step_(\d{8})$")


_RUN_ID = re.compile(r"^[0-9a-f]{32}$")


class TrackingError(DoorpassError):
    """The MLflow server cannot be reached or refuses a request."""


class PolicySourceError(DoorpassError):
    """A folder, run id or URI given for a policy names nothing that holds a policy checkpoint."""


def work_dir() -> Path:
    """The embedded defaults' folder, ``./work`` under the current directory."""
    return Path.cwd() / "work"


def resolve_tracking_uri(flag: str | None) -> str:
    """``--tracking-uri``, else ``$MLFLOW_TRACKING_URI``, else ``sqlite:///<cwd>/work/mlflow.db``."""
    uri = flag or os.environ.get("MLFLOW_TRACKING_URI")
    if uri:
        return uri
    folder = work_dir()
    folder.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{(folder / 'mlflow.db').resolve()}"


def client(tracking_uri: str):
    """An :class:`mlflow.MlflowClient` for ``tracking_uri`` (its model registry too)."""
    from mlflow import MlflowClient

    return MlflowClient(tracking_uri=tracking_uri, registry_uri=tracking_uri)


def experiment_id(tracking_uri: str) -> str:
    """Id of the training experiment, created on first use.

    With the embedded sqlite default its artifacts go to ``./work/mlartifacts``; a tracking server
    decides its own artifact store.
    """
    name = os.environ.get("MLFLOW_EXPERIMENT_NAME", EXPERIMENT_DEFAULT)
    mlflow_client = client(tracking_uri)
    try:
        experiment = mlflow_client.get_experiment_by_name(name)
        if experiment is not None:
            return experiment.experiment_id
        location = None
        if tracking_uri.startswith("sqlite:"):
            location = (Path(tracking_uri.removeprefix("sqlite:///")).parent / "mlartifacts").resolve().as_uri()
        return mlflow_client.create_experiment(name, artifact_location=location)
    except Exception as error:  # MLflow raises many types (connection, REST, sqlalchemy)
        raise TrackingError(f"MLflow at {tracking_uri} failed: {first_line(error)}") from None


def checkpoint_artifact(step: int) -> str:
    """Artifact path of the checkpoint folder of training step ``step``."""
    return f"{CHECKPOINTS_DIR}/step_{step:08d}"


def checkpoint_step(artifact_path: str) -> int | None:
    """The step of a checkpoint folder's artifact path, or ``None`` if it names none."""
    found = _CHECKPOINT_NAME.match(artifact_path.rstrip("/").rsplit("/", 1)[-1])
    return int(found.group(1)) if found else None


def download_artifacts(tracking_uri: str, run_id: str, artifact_path: str, destination: Path) -> Path:
    """Copy a run's artifact folder ``artifact_path`` to ``destination``; returns the local folder."""
    import mlflow.artifacts

    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")  # no bars in our output
    destination.mkdir(parents=True, exist_ok=True)
    try:
        local = mlflow.artifacts.download_artifacts(
            run_id=run_id, artifact_path=artifact_path, dst_path=str(destination), tracking_uri=tracking_uri
        )
    except Exception as error:  # MLflow raises many types (connection, REST, missing path)
        raise TrackingError(f"cannot download {artifact_path} of run {run_id}: {first_line(error)}") from None
    return Path(local)


def first_line(error: BaseException) -> str:
    """The first line of an error's message (MLflow's can hold whole server responses)."""
    text = str(error).strip().splitlines()
    return text[0] if text else type(error).__name__


def resolve_policy_source(source: str, tracking_uri: str, scratch: Path, flag: str) -> Path:
    """The local folder of the policy checkpoint (or deployment artifact) ``source`` names,
    downloaded into ``scratch``.

    ``source``: a local checkpoint or deployment folder (or one holding a single one), an MLflow run
    id (its newest complete checkpoint), or a ``runs:/``, ``models:/`` or ``mlflow-artifacts:/`` URI
    of a folder holding one. ``flag`` names the option in error messages (``--init-from``).
    """
    from doorpass.policy.checkpoint import INFO_FILE
    from doorpass.runtime.deployment import INFO_FILE as DEPLOYMENT_FILE

    def policy_in(folder: Path) -> Path:
        if (folder / INFO_FILE).is_file() or (folder / DEPLOYMENT_FILE).is_file():
            return folder
        if (folder / POLICY_DIR / INFO_FILE).is_file():
            return folder / POLICY_DIR
        # os.walk skips folders that vanish or cannot be read mid-walk (rglob raises on them).
        found = sorted(
            Path(root) for root, _, files in os.walk(folder) if INFO_FILE in files or DEPLOYMENT_FILE in files
        )
        if len(found) == 1:
            return found[0]
        if not found:
            raise PolicySourceError(
                f"{flag} {source}: holds no policy checkpoint ({INFO_FILE}) or deployment ({DEPLOYMENT_FILE})"
            )
        raise PolicySourceError(f"{flag} {source}: holds {len(found)} policy checkpoints; name one of them")

    local = Path(source).expanduser()
    if local.is_dir():
        return policy_in(local)
    shutil.rmtree(scratch, ignore_errors=True)
    run_id = source.removeprefix("runs:/").strip("/")
    if _RUN_ID.match(run_id):
        try:
            run = client(tracking_uri).get_run(run_id)
        except Exception as error:  # MLflow raises several types for unknown runs
            raise PolicySourceError(f"{flag} {run_id}: no such MLflow run ({first_line(error)})") from None
        last = run.data.tags.get(LAST_CHECKPOINT_TAG)
        if last is None:
            raise PolicySourceError(f"{flag} {run_id}: the run has no checkpoint yet")
        return policy_in(download_artifacts(tracking_uri, run_id, f"{last}/{POLICY_DIR}", scratch))
    if source.startswith(("runs:/", "models:/", "mlflow-artifacts:/")):
        import mlflow.artifacts

        os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")
        scratch.mkdir(parents=True, exist_ok=True)
        try:
            # MLflow resolves models:/ with its global registry, not the one given: resolve it here
            uri = model_version(tracking_uri, source).source if source.startswith("models:/") else source
            folder = mlflow.artifacts.download_artifacts(
                artifact_uri=uri, dst_path=str(scratch), tracking_uri=tracking_uri, registry_uri=tracking_uri
            )
        except Exception as error:  # MLflow raises several types for unknown runs, models, paths
            raise PolicySourceError(f"{flag} {source}: cannot download it ({first_line(error)})") from None
        return policy_in(Path(folder))
    raise PolicySourceError(f"{flag} {source}: not a checkpoint folder, an MLflow run id, or a runs:/ or models:/ URI")


def model_version(tracking_uri: str, uri: str):
    """The registry's :class:`mlflow.entities.model_registry.ModelVersion` that ``models:/NAME/VERSION``
    or ``models:/NAME@ALIAS`` names (MLflow's own error when there is none)."""
    name_and_version = uri.removeprefix("models:/").strip("/")
    registry = client(tracking_uri)
    if "@" in name_and_version:
        name, alias = name_and_version.split("@", 1)
        return registry.get_model_version_by_alias(name, alias)
    name, _, version = name_and_version.partition("/")
    return registry.get_model_version(name, version)
