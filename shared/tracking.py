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
import socket
from pathlib import Path
from urllib.parse import urlsplit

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
EXPERIMENT_KIND_TAG = "mlflow.experimentKind"
"""Experiment tag naming what an experiment is for; MLflow 3 UIs that read it open the matching view."""
EXPERIMENT_KIND_TRAINING = "custom_model_development"
"""That tag's value for model training (the UI's "Machine learning" kind: runs, metrics, models)."""
TRAINING_VIEW_QUERY = "workflowType=machine_learning"
"""URL query opening a page of the MLflow UI in its model-training view; MLflow 3.18's UI takes its
view from it, else from that browser's last choice, which starts as GenAI (see :func:`ui_page`)."""
CHECKPOINTS_DIR = "checkpoints"
POLICY_DIR = "policy"
_CHECKPOINT_NAME = re.compile(r"^step_(\d{8})$")


_RUN_ID = re.compile(r"^[0-9a-f]{32}$")
_SCHEMA_MISMATCH = re.compile(r"found version (\w+), but expected (\w+)")
"""MLflow's words when a database's schema is not its own (``mlflow.store.db.utils``)."""
REACH_TIMEOUT_S = 3.0
"""How long (s) a tracking server (its ``/health``) or a database server (a TCP connection) has to
answer before it is called unreachable."""
_ANSWERED: set[str] = set()
"""Tracking URIs whose server answered in this process (each is checked once)."""
_DATABASE_PORTS = {"postgresql": 5432, "mysql": 3306, "mssql": 1433}
"""Default ports of the database servers MLflow can keep its tables in."""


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
    """An :class:`mlflow.MlflowClient` for ``tracking_uri`` (its model registry too).

    Raises :class:`TrackingError`, one line, when a tracking server or a database server does not
    answer (:func:`check_tracking_server`), or a database cannot be opened, for instance one at a
    schema version other than this MLflow's (nothing is written to it then).
    """
    from mlflow import MlflowClient

    check_tracking_server(tracking_uri)
    try:
        return MlflowClient(tracking_uri=tracking_uri, registry_uri=tracking_uri)
    except Exception as error:  # MLflow and sqlalchemy raise many types while opening a database
        mismatch = _SCHEMA_MISMATCH.search(str(error))
        if mismatch is None:
            raise TrackingError(f"MLflow at {shown_uri(tracking_uri)} failed: {first_line(error)}") from None
        import mlflow

        found, expected = mismatch.groups()
        raise TrackingError(
            f"the MLflow database at {shown_uri(tracking_uri)} is at schema version {found}, but MLflow "
            f"{mlflow.__version__} uses {expected}: back it up and `mlflow db upgrade` it if it is older, or use "
            "the MLflow that wrote it"
        ) from None


def check_tracking_server(tracking_uri: str) -> None:
    """Raise :class:`TrackingError` unless what ``tracking_uri`` names answers within
    :data:`REACH_TIMEOUT_S`: an ``http(s)://`` tracking server its ``/health``, a database server
    (``postgresql://``, ``mysql://``, ``mssql://``) a TCP connection; sqlite files are left to MLflow.

    Checked once per URI and process: without it MLflow retries an absent server for minutes. A
    tracking server is asked through MLflow's own HTTP client, so its TLS and credential settings
    (``MLFLOW_TRACKING_*``) apply.
    """
    if tracking_uri in _ANSWERED:
        return
    parts = urlsplit(tracking_uri)
    dialect = parts.scheme.split("+", 1)[0]
    if dialect in ("http", "https"):
        from mlflow.utils.credentials import get_default_host_creds
        from mlflow.utils.rest_utils import http_request

        where = f"the MLflow tracking server at {shown_uri(tracking_uri)}"
        try:
            response = http_request(
                get_default_host_creds(tracking_uri), "/health", "GET", max_retries=0, timeout=REACH_TIMEOUT_S,
                raise_on_status=False,
            )  # fmt: skip
        except Exception as error:  # MLflow wraps requests' and urllib3's errors around the OS's
            raise TrackingError(f"cannot reach {where}: {_root_cause(error)}") from None
        if response.status_code >= 500:  # a proxy in front of a server that is down, or a failing server
            raise TrackingError(f"{where} answers {response.status_code} {response.reason}")
    elif dialect in _DATABASE_PORTS and parts.hostname:
        try:
            with socket.create_connection((parts.hostname, parts.port or _DATABASE_PORTS[dialect]), REACH_TIMEOUT_S):
                pass
        except OSError as error:
            reason = _root_cause(error)
            raise TrackingError(f"cannot reach the MLflow database at {shown_uri(tracking_uri)}: {reason}") from None
    _ANSWERED.add(tracking_uri)


def shown_uri(uri: str) -> str:
    """``uri`` with any password replaced by ``***`` (database URIs carry one), for messages."""
    parts = urlsplit(uri)
    if parts.password is None:
        return uri
    return parts._replace(netloc=parts.netloc.replace(f":{parts.password}@", ":***@", 1)).geturl()


def _root_cause(error: BaseException) -> str:
    """The innermost cause of ``error`` in words: ``Connection refused``, ``timed out``."""
    while (error.__cause__ or error.__context__) is not None:
        error = error.__cause__ or error.__context__
    if isinstance(error, TimeoutError):
        return "timed out"
    return (error.strerror if isinstance(error, OSError) else None) or first_line(error)


def experiment_id(tracking_uri: str) -> str:
    """Id of the training experiment, created on first use and marked as model training
    (:data:`EXPERIMENT_KIND_TAG`; an existing experiment without the mark gets it).

    With the embedded sqlite default its artifacts go to ``./work/mlartifacts``; a tracking server
    decides its own artifact store.
    """
    name = os.environ.get("MLFLOW_EXPERIMENT_NAME", EXPERIMENT_DEFAULT)
    mlflow_client = client(tracking_uri)
    try:
        experiment = mlflow_client.get_experiment_by_name(name)
        if experiment is not None:
            found = experiment.experiment_id
            if EXPERIMENT_KIND_TAG not in experiment.tags:  # one a user marked otherwise stays so
                mlflow_client.set_experiment_tag(found, EXPERIMENT_KIND_TAG, EXPERIMENT_KIND_TRAINING)
            return found
        location = None
        if tracking_uri.startswith("sqlite:"):
            location = (Path(tracking_uri.removeprefix("sqlite:///")).parent / "mlartifacts").resolve().as_uri()
        kind = {EXPERIMENT_KIND_TAG: EXPERIMENT_KIND_TRAINING}
        return mlflow_client.create_experiment(name, artifact_location=location, tags=kind)
    except Exception as error:  # MLflow raises many types (connection, REST, sqlalchemy)
        raise TrackingError(f"MLflow at {tracking_uri} failed: {first_line(error)}") from None


def ui_page(ui_url: str, experiment_id: str, run_id: str | None = None) -> str:
    """The MLflow UI's page of an experiment, or of one of its runs, in the model-training view.

    ``ui_url``: where the UI is served, e.g. ``http://127.0.0.1:5000`` for ``mlflow ui``.
    """
    page = f"{ui_url.rstrip('/')}/#/experiments/{experiment_id}" + (f"/runs/{run_id}" if run_id else "")
    return f"{page}?{TRAINING_VIEW_QUERY}"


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
