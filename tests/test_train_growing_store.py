"""``doorpass train`` on a store that is still being collected into: new episodes join at the next
checkpoint, are sampled from then on, and the run's dataset tags follow.

The added episodes are told apart by their actions, shifted far outside the range the run's
normalization was computed on: the loss of every batch holding one of their windows is far above
the losses before, so the loss curve shows from which step they were sampled."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import statistics
import subprocess
import sys
import time

import pytest
from mlflow import MlflowClient

from doorpass.data import EpisodeStore
from doorpass.data.synthetic import synthetic_episode
from doorpass import tracking
from train_support import STATE_TINY, sets, write_store

IMAGE = (24, 32)
ACTION_SHIFT = 50.0
"""Added to the added episodes' actions (the first episodes' lie within [-1, 1])."""


@pytest.mark.slow  # 200 training steps while the test writes into the store
def test_episodes_added_during_a_run_are_trained_on_from_the_next_checkpoint(tmp_path):
    store_path = write_store(tmp_path / "store.zarr", episodes=3, image=IMAGE)
    tracking_uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(tracking_uri)
    command = [
        sys.executable, "-m", "doorpass.cli", "train", "--store", str(store_path), "--config", "state",
        "--steps", "200", "--batch-size", "16", "--checkpoint-every", "10", *sets(STATE_TINY),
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
                episode = synthetic_episode(0, index, steps=24, image_size=IMAGE)
                store.write(dataclasses.replace(episode, action=episode.action + ACTION_SHIFT))
            added = True
    stdout, stderr = process.communicate(timeout=240)
    assert added, "the run finished or never checkpointed before episodes could be added"
    assert process.returncode == 0, stderr[-3000:]
    summary = json.loads(stdout.strip().splitlines()[-1])
    tags = client.get_run(summary["run_id"]).data.tags
    assert tags["doorpass.dataset.episodes"] == "5"
    assert tags["doorpass.dataset.fingerprint"] == EpisodeStore.open(store_path).fingerprint()
    # the two episodes are written one after the other, so a checkpoint may fall between them: the
    # first growth the trainer reports is where the shifted actions start
    growths = [(int(n), int(step)) for n, step in re.findall(r"store grew: (\d+) episodes from step (\d+) on", stderr)]
    assert growths and growths[-1][0] == 5, stderr[-3000:]
    assert client.get_run(summary["run_id"]).info.status == "FINISHED"

    # 2 of the 5 episodes are new, so nearly every batch of 16 windows holds some of theirs
    since = growths[0][1]
    losses = {m.step: m.value for m in client.get_metric_history(summary["run_id"], "train/loss")}
    before = [losses[step] for step in range(1, since + 1)]
    after = [losses[step] for step in range(since + 1, since + 6)]
    assert statistics.median(after) > 10 * max(before), (before[-5:], after)
