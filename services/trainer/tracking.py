"""The trainer's MLflow I/O: where the tracking server is, which run a command owns, what it logs.

Every call goes through :class:`mlflow.MlflowClient` with an explicit run id, so the single-process
loop and the rank-0 worker of a Ray Train job log the same way.

A command's run is found again by the tag :data:`IDENTITY_TAG`, a hash of what makes the command
(store path, resolved config, fine-tuning source, run name); rerunning a killed command therefore
continues the run it started.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from doorpass.tracking import LAST_CHECKPOINT_TAG, LAST_STEP_TAG, TrackingError, client, experiment_id, first_line

IDENTITY_TAG = "doorpass.train.identity"
ERROR_TAG = "doorpass.train.error"
MAX_PARAM_LENGTH = 6000
"""MLflow's limit on a param value (characters)."""


def identity(parts: Mapping[str, Any]) -> str:
    """A 16-hex-digit hash of a command's identity (JSON of ``parts``, keys sorted)."""
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def find_or_create_run(tracking_uri: str, identity_hash: str, run_name: str | None, tags: Mapping[str, str]):
    """The newest run tagged with ``identity_hash`` (marked RUNNING again), or a new one.

    Returns ``(run, resumed)``; ``resumed`` is True when an existing run was found.
    """
    mlflow_client = client(tracking_uri)
    exp_id = experiment_id(tracking_uri)
    try:
        found = mlflow_client.search_runs(
            [exp_id],
            filter_string=f"tags.`{IDENTITY_TAG}` = '{identity_hash}'",
            order_by=["attributes.start_time DESC"],
            max_results=1,
        )
        if found:
            run = found[0]
            mlflow_client.update_run(run.info.run_id, status="RUNNING")
            if ERROR_TAG in run.data.tags:
                mlflow_client.delete_tag(run.info.run_id, ERROR_TAG)
            return run, True
        run = mlflow_client.create_run(exp_id, tags={IDENTITY_TAG: identity_hash, **tags}, run_name=run_name)
        return run, False
    except Exception as error:
        raise TrackingError(f"MLflow at {tracking_uri} failed: {first_line(error)}") from None


def flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": "1"}``: a resolved config as MLflow params."""
    out: dict[str, str] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        else:
            text = json.dumps(value) if isinstance(value, (list, tuple, bool)) or value is None else str(value)
            out[name] = text[:MAX_PARAM_LENGTH]
    return out


class RunLogger:
    """Buffered metric logging into one run; flushes every ``flush_every`` steps in one request.

    Every step's values are kept (with their step numbers); only the requests are batched, since a
    request per step would cost more than a ``cpu-small`` training step.
    """

    def __init__(self, tracking_uri: str, run_id: str, flush_every: int):
        self.run_id = run_id
        self._client = client(tracking_uri)
        self._flush_every = flush_every
        self._pending: list[Any] = []

    def log_params(self, params: Mapping[str, str]) -> None:
        """Log params not yet on the run (a resumed run already holds them; MLflow refuses changes)."""
        from mlflow.entities import Param

        existing = self._client.get_run(self.run_id).data.params
        new = [Param(k, v) for k, v in params.items() if k not in existing]
        for start in range(0, len(new), 100):
            self._client.log_batch(self.run_id, params=new[start : start + 100])

    def set_tags(self, tags: Mapping[str, Any]) -> None:
        from mlflow.entities import RunTag

        self._client.log_batch(self.run_id, tags=[RunTag(k, str(v)) for k, v in tags.items()])

    def log_dataset(self, store: str, fingerprint: str, episodes: int, steps: int) -> None:
        """Record the episode set as the run's training input (the UI's Datasets panel)."""
        from mlflow.entities import Dataset, DatasetInput, InputTag

        profile = json.dumps({"episodes": episodes, "steps": steps})
        dataset = Dataset(Path(store).name, fingerprint, "local", json.dumps({"uri": store}), profile=profile)
        tags = [InputTag("mlflow.data.context", "training")]
        self._client.log_inputs(self.run_id, datasets=[DatasetInput(dataset, tags=tags)])

    def log_metrics(self, metrics: Mapping[str, float], step: int) -> None:
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        self._pending.extend(Metric(k, float(v), now, step) for k, v in metrics.items())
        if step % self._flush_every == 0:
            self.flush()

    def flush(self) -> None:
        for start in range(0, len(self._pending), 1000):
            self._client.log_batch(self.run_id, metrics=self._pending[start : start + 1000])
        self._pending = []

    def log_checkpoint(self, local_dir: Path, artifact_path: str, step: int) -> None:
        """Upload a checkpoint folder, then point :data:`LAST_CHECKPOINT_TAG` at it.

        The tag moves only after the upload returned, so a kill mid-upload leaves the previous
        checkpoint as the one a resume reads.
        """
        self.flush()
        self._client.log_artifacts(self.run_id, str(local_dir), artifact_path)
        self.set_tags({LAST_CHECKPOINT_TAG: artifact_path, LAST_STEP_TAG: step})

    def finish(self, status: str, error: str | None = None) -> None:
        """End the run: ``FINISHED``, or ``FAILED`` with ``error`` as a tag."""
        self.flush()
        if error is not None:
            self.set_tags({ERROR_TAG: error[:MAX_PARAM_LENGTH]})
        self._client.set_terminated(self.run_id, status=status)
