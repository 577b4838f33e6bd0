"""``doorpass evaluator serve`` beside a real training run: each checkpoint scored once, ever.

Real processes throughout: the trainer and the evaluator are separate ``doorpass`` processes on one
sqlite MLflow; the evaluator starts its own local Ray. Episodes are 1 s long so scoring is quick.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mlflow import MlflowClient

from doorpass.services.evaluator.records import scored_tag
from doorpass.tracking import LAST_STEP_TAG, experiment_id
from train_support import STATE_TINY, run_here, sets, write_store

SERVE = ["evaluator", "serve", "--episodes", "1", "--workers", "1", "--seed", "77", "--set", "episode.time_limit=1.0"]
KEY = "nominal/seed_77"
"""The records of the service's evaluations: seed 77 is not the default, so its own series."""


def _serve(tracking_uri: str, cwd: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    command = [sys.executable, "-m", "doorpass.cli", *SERVE, *extra, "--tracking-uri", tracking_uri, "--json"]
    return subprocess.Popen(command, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _records(client: MlflowClient, run_id: str, steps: list[int]) -> dict[int, dict | None]:
    tags = client.get_run(run_id).data.tags
    return {s: json.loads(tags[scored_tag(KEY, s)]) if scored_tag(KEY, s) in tags else None
            for s in steps}  # fmt: skip


def _summary(process: subprocess.Popen, timeout: float = 120) -> dict:
    out, err = process.communicate(timeout=timeout)
    assert process.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.slow
def test_serve_scores_each_new_checkpoint_once_across_restarts_and_records_what_does_not_load(tmp_path, new_mlflow_db):
    store = write_store(tmp_path / "store.zarr", episodes=2)
    tracking_uri = f"sqlite:///{new_mlflow_db(tmp_path)}"
    client = MlflowClient(tracking_uri)
    broken = _damaged_run(tracking_uri, tmp_path)  # a run whose checkpoint does not load, waiting already
    server = _serve(tracking_uri, tmp_path, "--every", "1")
    try:
        train = ["train", "--store", str(store), "--config", "state", "--steps", "4", "--checkpoint-every", "2",
                 "--batch-size", "8", *sets(STATE_TINY)]  # fmt: skip
        run_id = run_here(train, tracking_uri, tmp_path)["run_id"]
        deadline = time.monotonic() + 480
        while time.monotonic() < deadline:
            records = _records(client, run_id, [2, 4])
            if all(r is not None and r["status"] == "done" for r in records.values()):
                break
            assert server.poll() is None, server.communicate()[1][-3000:]
            time.sleep(1)
        else:
            pytest.fail(f"not every checkpoint was scored in time: {records}")
        server.send_signal(signal.SIGTERM)
        first = _summary(server)
    finally:
        if server.poll() is None:
            server.kill()
    assert first["scored"] == 2 and first["errors"] == 1
    error = _records(client, broken, [2])[2]
    assert error["status"] == "error" and "not readable JSON" in error["error"]
    for name in ("success_rate", "chunk_latency_p50_ms"):
        assert sorted(m.step for m in client.get_metric_history(run_id, f"eval/{KEY}/{name}")) == [2, 4]
    # a restart finds nothing left to score (errors are not retried blindly), and scores nothing twice
    again = _summary(_serve(tracking_uri, tmp_path, "--once"))
    assert again["scored"] == 0 and again["errors"] == 0
    assert len(client.get_metric_history(run_id, f"eval/{KEY}/success_rate")) == 2


def _damaged_run(tracking_uri: str, folder: Path) -> str:
    """A run in the trainer's experiment whose complete checkpoint at step 2 is not a checkpoint."""
    client = MlflowClient(tracking_uri)
    broken = client.create_run(experiment_id(tracking_uri), run_name="broken").info.run_id
    damaged = folder / "damaged"
    damaged.mkdir()
    (damaged / "policy.json").write_text("{not json")
    client.log_artifacts(broken, str(damaged), "checkpoints/step_00000002/policy")
    client.set_tag(broken, LAST_STEP_TAG, "2")
    return broken


@pytest.mark.slow
def test_sigterm_stops_between_episodes_and_releases_the_checkpoint_unscored(tmp_path, new_mlflow_db):
    store = write_store(tmp_path / "store.zarr", episodes=2)
    tracking_uri = f"sqlite:///{new_mlflow_db(tmp_path)}"
    train = ["train", "--store", str(store), "--config", "state", "--steps", "2", "--checkpoint-every", "2",
             "--batch-size", "8", *sets(STATE_TINY)]  # fmt: skip
    run_id = run_here(train, tracking_uri, tmp_path)["run_id"]
    client = MlflowClient(tracking_uri)
    server = _serve(tracking_uri, tmp_path, "--once", "--episodes", "50")
    try:
        deadline = time.monotonic() + 120
        while (_records(client, run_id, [2])[2] or {}).get("status") != "claimed":
            assert time.monotonic() < deadline and server.poll() is None, "the evaluator never claimed the checkpoint"
            time.sleep(0.5)
        time.sleep(3)  # episodes in flight
        server.send_signal(signal.SIGTERM)
        summary = _summary(server, timeout=120)
    finally:
        if server.poll() is None:
            server.kill()
    assert summary["released"] == 1 and summary["scored"] == 0
    assert _records(client, run_id, [2])[2] is None  # released: the next evaluator scores it
    assert client.get_metric_history(run_id, f"eval/{KEY}/success_rate") == []
    assert _summary(_serve(tracking_uri, tmp_path, "--once"))["scored"] == 1
