"""``doorpass dataset info`` and ``export`` on a store written through the real store code."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import zarr

from doorpass.data import SCHEMA_VERSION, EpisodeStore, StoreShapes
from doorpass.data.synthetic import synthetic_episode

DOORPASS = [sys.executable, "-m", "doorpass.cli"]


def doorpass(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*DOORPASS, *args], capture_output=True, text=True, timeout=120)


def make_store(path, steps=(12, 7, 9)):
    store = EpisodeStore.open_for_writing(path, StoreShapes.for_images(180, 240), "paper")
    episodes = [synthetic_episode(0, i, steps=n) for i, n in enumerate(steps)]
    for episode in episodes:
        store.write(episode)
    store.write(synthetic_episode(0, len(steps), steps=5, success=False))
    return store, episodes


def test_info_counts_episodes_steps_and_bytes(tmp_path):
    store, _ = make_store(tmp_path / "s.zarr")
    run = doorpass("dataset", "info", "--store", str(tmp_path / "s.zarr"), "--json")
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    assert (summary["episodes"], summary["successes"], summary["failed"]) == (4, 3, 1)
    assert summary["success_rate"] == 0.75
    assert (summary["steps"], summary["failed_steps"]) == (28, 5)
    assert summary["bytes"] == store.stored_bytes()
    assert summary["schema_version"] == SCHEMA_VERSION and summary["preset"] == "paper"
    assert summary["shapes"]["images/head"] == [180, 240, 3] and summary["shapes"]["action"] == [17]
    assert summary["fingerprint"] == store.fingerprint()


def test_export_is_a_replay_buffer_of_the_successful_episodes(tmp_path):
    _, episodes = make_store(tmp_path / "s.zarr")
    out = tmp_path / "export" / "replay.zarr"
    run = doorpass("dataset", "export", "--store", str(tmp_path / "s.zarr"), "--out", str(out), "--json")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout.strip().splitlines()[-1])["steps"] == 28

    assert (out / ".zgroup").is_file()  # zarr format 2: zarr 2.x tools read it too
    root = zarr.open_group(str(out), mode="r")
    np.testing.assert_array_equal(root["meta/episode_ends"][:], [12, 19, 28])
    np.testing.assert_array_equal(root["data/action"][:], np.concatenate([e.action for e in episodes]))
    np.testing.assert_array_equal(root["data/head"][12:19], episodes[1].images["head"])
    assert root["data/right_wrist"].shape == (28, 180, 240, 3)
    assert root.attrs["doorpass_export"]["episode_keys"] == ["c0-e000000", "c0-e000001", "c0-e000002"]

    again = doorpass("dataset", "export", "--store", str(tmp_path / "s.zarr"), "--out", str(out))
    assert again.returncode == 2 and "already exists" in again.stderr


def test_info_of_a_missing_store_is_one_line(tmp_path):
    run = doorpass("dataset", "info", "--store", str(tmp_path / "nope.zarr"))
    assert run.returncode == 2 and run.stderr.strip() == f"error: no episode store at {tmp_path / 'nope.zarr'}"
