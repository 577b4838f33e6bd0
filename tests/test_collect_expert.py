"""``doorpass collect`` end to end: the real expert on a local Ray, through the command line."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from doorpass.data import EpisodeStore, episode_key

pytestmark = pytest.mark.slow

# Short episodes (3 s of simulated time) keep the test quick; the rollouts are the real expert's.
SHORT = ["--set", "episode.time_limit=3.0"]


def collect(*args: str) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "doorpass.cli", "collect", *args, *SHORT, "--json"]
    return subprocess.run(command, capture_output=True, text=True, timeout=300)


def test_collect_runs_the_expert_into_the_store_and_a_rerun_adds_nothing(tmp_path):
    path = tmp_path / "demos.zarr"
    run = collect("--store", str(path), "--episodes", "3", "--workers", "2", "--seed", "4")
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    assert summary["written"] == summary["episodes"] == 3
    assert summary["successes"] + summary["failed"] == 3
    assert summary["compression_ratio"] > 2 and summary["episodes_per_minute"] > 0

    store = EpisodeStore.open(path)
    keys = sorted(store.keys() + store.keys("failed"))
    assert keys == [episode_key(4, i) for i in range(3)]
    episode = store.read_episode(keys[0])
    assert episode.images["head"].shape == (episode.steps, 180, 240, 3)
    assert episode.images["head"].std() > 0  # rendered, not blank
    assert episode.meta.collection_seed == 4 and episode.meta.preset == "paper"

    again = collect("--store", str(path), "--episodes", "3", "--workers", "2", "--seed", "4")
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout.strip().splitlines()[-1])["written"] == 0
    assert store.fingerprint() == summary["fingerprint"]
