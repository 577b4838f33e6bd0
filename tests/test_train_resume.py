"""A training run killed with SIGKILL and started again with the same command continues its MLflow
run from the last checkpoint, and ends with the weights an uninterrupted run reaches."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import torch
from mlflow import MlflowClient

from doorpass.policy.checkpoint import load_tensors
from doorpass import tracking
from train_support import STATE_TINY, run_cli, sets, summary_of, write_store

STEPS = 150
EVERY = 10


def _command(store, tracking_uri, run_name):
    return [
        "train", "--store", str(store), "--config", "state", "--steps", str(STEPS), "--batch-size", "16",
        "--checkpoint-every", str(EVERY), "--run-name", run_name, *sets(STATE_TINY),
    ]  # fmt: skip


@pytest.mark.slow
def test_sigkilled_run_resumes_the_same_mlflow_run_and_matches_an_uninterrupted_one(tmp_path, new_mlflow_db):
    store = write_store(tmp_path / "store.zarr", episodes=3, image=(24, 32))
    tracking_uri = f"sqlite:///{new_mlflow_db(tmp_path)}"
    client = MlflowClient(tracking_uri)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    command = [sys.executable, "-m", "doorpass.cli", *_command(store, tracking_uri, "killed"),
               "--tracking-uri", tracking_uri, "--json"]  # fmt: skip

    process = subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    killed_at = None
    deadline = time.monotonic() + 120
    while killed_at is None and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
        runs = _runs(client)
        if runs and runs[0].data.tags.get(tracking.LAST_STEP_TAG):
            process.send_signal(signal.SIGKILL)
            process.wait()
            killed_at = int(_runs(client)[0].data.tags[tracking.LAST_STEP_TAG])
    process.stdout.close()
    process.stderr.close()
    assert killed_at is not None and 0 < killed_at < STEPS, "the run finished or never checkpointed before the kill"
    (run_before,) = _runs(client)
    assert run_before.info.status == "RUNNING"  # a killed process cannot close its run

    resumed = summary_of(run_cli(_command(store, tracking_uri, "killed"), tracking_uri, tmp_path))
    assert resumed["run_id"] == run_before.info.run_id and resumed["resumed"]
    assert killed_at <= resumed["start_step"] < STEPS and resumed["steps"] == STEPS
    run_after = client.get_run(resumed["run_id"])
    assert run_after.info.status == "FINISHED"
    assert run_after.data.tags[tracking.LAST_STEP_TAG] == str(STEPS)
    logged_steps = {m.step for m in client.get_metric_history(resumed["run_id"], "train/loss")}
    assert logged_steps == set(range(1, STEPS + 1))

    again = summary_of(run_cli(_command(store, tracking_uri, "killed"), tracking_uri, tmp_path))
    assert again["run_id"] == resumed["run_id"] and again["start_step"] == STEPS  # nothing left to do

    straight = summary_of(run_cli(_command(store, tracking_uri, "straight"), tracking_uri, tmp_path))
    assert straight["run_id"] != resumed["run_id"] and straight["start_step"] == 0
    for weights in ("model.safetensors", "ema.safetensors"):
        a, _ = load_tensors(os.path.join(resumed["checkpoint"], "policy", weights))
        b, _ = load_tensors(os.path.join(straight["checkpoint"], "policy", weights))
        assert a.keys() == b.keys()
        assert all(torch.equal(a[k], b[k]) for k in a), f"{weights} differ after resuming"


def _runs(client):
    experiment = client.get_experiment_by_name(tracking.EXPERIMENT_DEFAULT)
    if experiment is None:
        return []
    return client.search_runs([experiment.experiment_id], "tags.`mlflow.runName` = 'killed'")
