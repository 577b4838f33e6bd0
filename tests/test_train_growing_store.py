"""``doorpass train`` on a store that is still being collected into: new episodes join at the next
checkpoint, and the run's dataset tags follow."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from mlflow import MlflowClient

from doorpass.data import EpisodeStore
from doorpass.data.synthetic import synthetic_episode
from doorpass import tracking
from train_support import STATE_TINY, sets, write_store

IMAGE = (24, 32)


def test_episodes_added_during_a_run_are_trained_on_from_the_next_checkpoint(tmp_path):
    store_path = write_store(tmp_path / "store.zarr", episodes=3, image=IMAGE)
    tracking_uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(tracking_uri)
    command = [
        sys.executable, "-m", "doorpass.cli", "train", "--store", str(store_path), "--config", "state",
        "--steps", "400", "--batch-size", "16", "--checkpoint-every", "10", *sets(STATE_TINY),
        "--tracking-uri", tracking_uri, "--json",
    ]  # fmt: skip
    env = dict(os.environ, OMP_NUM_THREADS="1")
    process = subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    added = False
    deadline = time.monotonic() + 180
    while not added and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
        experiment = client.get_experiment_by_name(tracking.EXPERIMENT_DEFAULT)
        runs = client.search_runs([experiment.experiment_id]) if experiment else []
        if runs and runs[0].data.tags.get(tracking.LAST_STEP_TAG):
            store = EpisodeStore.open(store_path)
            for index in (3, 4):
                store.write(synthetic_episode(0, index, steps=24, image_size=IMAGE))
            added = True
    stdout, stderr = process.communicate(timeout=240)
    assert added, "the run finished or never checkpointed before episodes could be added"
    assert process.returncode == 0, stderr[-3000:]
    summary = json.loads(stdout.strip().splitlines()[-1])
    tags = client.get_run(summary["run_id"]).data.tags
    assert tags["doorpass.dataset.episodes"] == "5"
    assert tags["doorpass.dataset.fingerprint"] == EpisodeStore.open(store_path).fingerprint()
    assert "store grew: 5 episodes from step" in stderr
    assert client.get_run(summary["run_id"]).info.status == "FINISHED"
