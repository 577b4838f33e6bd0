"""The collector on a real local Ray: resume, worker crashes, determinism, bad input.

Rollouts here are synthetic episodes with the real shapes (``synthetic_rollout``) so the tests
exercise Ray, the collector and the store, not the expert; ``test_collect_expert.py`` runs the
real expert through the command line.
"""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import ray.cloudpickle

from doorpass.data import EpisodeStore, StoreFullError, StoreShapes, episode_key
from doorpass.data.synthetic import synthetic_rollout
from doorpass.services.collector.collect import CollectionError, CollectionRequest, collect
from doorpass.sim.config import SimConfig

# Rollout helpers defined here travel to Ray workers by value.
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])

SIM = SimConfig()  # the paper preset
SHAPES = StoreShapes.for_images(SIM.images.height, SIM.images.width)
DOORPASS = [sys.executable, "-m", "doorpass.cli"]


def request(store: Path, episodes: int, workers: int = 2, seed: int = 0) -> CollectionRequest:
    return CollectionRequest(
        store=store,
        episodes=episodes,
        workers=workers,
        seed=seed,
        preset="paper",
        scenario="nominal",
        sim_config=SIM,
        shapes=SHAPES,
    )


def rollout_that_records_its_pid(
    sim_config, preset_name, scenario, collection_seed, index, render=True, pid_dir="", slow_index=-1
):
    """The synthetic rollout, leaving ``<index>.<pid>`` in ``pid_dir``; ``slow_index`` takes 30 s the first time."""
    first_attempt = not any(Path(pid_dir).glob(f"{index}.*"))
    (Path(pid_dir) / f"{index}.{os.getpid()}").touch()
    if index == slow_index and first_attempt:
        time.sleep(30)
    return synthetic_rollout(sim_config, preset_name, scenario, collection_seed, index, render)


def rollout_that_raises_for_episode_1(sim_config, preset_name, scenario, collection_seed, index, render=True):
    if index == 1:
        raise ValueError("the expert lost its way")
    return synthetic_rollout(sim_config, preset_name, scenario, collection_seed, index, render)


def test_collects_keeps_failures_apart_and_resumes_without_duplicates(ray_session, tmp_path):
    path = tmp_path / "demos.zarr"
    first = collect(request(path, episodes=5), synthetic_rollout)
    assert first["written"] == 5 and first["already_present"] == 0
    assert (first["successes"], first["failed"]) == (4, 1)  # index 3 fails
    assert first["compression_ratio"] > 1 and first["bytes"] > 0 and first["steps"] == 5 * 24

    again = collect(request(path, episodes=8), synthetic_rollout)  # a larger collection completes it
    assert (again["written"], again["already_present"]) == (3, 5)
    assert collect(request(path, episodes=8), synthetic_rollout)["written"] == 0

    store = EpisodeStore.open(path)
    assert store.keys() == [episode_key(0, i) for i in (0, 1, 2, 4, 5, 6)]
    assert store.keys("failed") == [episode_key(0, 3), episode_key(0, 7)]
    assert again["fingerprint"] == store.fingerprint()
    node = ray_session.get_runtime_context().get_node_id()
    assert {store.attrs(k)["collection"]["node_id"] for k in store.keys()} == {node}


def test_episodes_depend_on_seed_and_index_alone_not_on_workers(ray_session, tmp_path):
    one = collect(request(tmp_path / "one.zarr", episodes=4, workers=1, seed=5), synthetic_rollout)
    two = collect(request(tmp_path / "two.zarr", episodes=4, workers=2, seed=5), synthetic_rollout)
    assert one["fingerprint"] == two["fingerprint"]
    a, b = EpisodeStore.open(tmp_path / "one.zarr"), EpisodeStore.open(tmp_path / "two.zarr")
    for key in a.keys():
        assert a.meta(key) == b.meta(key)
        np.testing.assert_array_equal(a.read(key, "images/head"), b.read(key, "images/head"))


def test_a_worker_killed_mid_episode_loses_nothing_and_its_episode_is_redone(ray_session, tmp_path):
    pid_dir = tmp_path / "pids"
    pid_dir.mkdir()
    rollout = functools.partial(rollout_that_records_its_pid, pid_dir=str(pid_dir), slow_index=2)
    killed: list[int] = []

    def kill_the_worker_of_episode_2() -> None:
        deadline = time.monotonic() + 60
        while not killed and time.monotonic() < deadline:
            for marker in pid_dir.glob("2.*"):
                pid = int(marker.suffix[1:])
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            time.sleep(0.01)

    killer = threading.Thread(target=kill_the_worker_of_episode_2)
    killer.start()
    summary = collect(request(tmp_path / "s.zarr", episodes=6), rollout)
    killer.join()

    assert killed, "the worker running episode 2 was not found"
    assert summary["written"] == 6
    store = EpisodeStore.open(tmp_path / "s.zarr")
    assert sorted(store.keys() + store.keys("failed")) == [episode_key(0, i) for i in range(6)]
    redone = store.attrs(episode_key(0, 2))["collection"]
    assert redone["worker_pid"] != killed[0]  # written by the retried task, in a new worker
    assert len(list(pid_dir.glob("2.*"))) == 2
    assert not [p for p in (tmp_path / "s.zarr" / "staging").iterdir() if p.is_dir()]


def test_a_rollout_that_raises_is_reported_and_the_others_are_kept(ray_session, tmp_path):
    raised = "1 of 3 rollouts raised .first: episode 1: ValueError: the expert lost its way"
    with pytest.raises(CollectionError, match=raised):
        collect(request(tmp_path / "s.zarr", episodes=3), rollout_that_raises_for_episode_1)
    assert EpisodeStore.open(tmp_path / "s.zarr").keys() == [episode_key(0, 0), episode_key(0, 2)]
    # Once the expert is fixed, the same collection completes.
    assert collect(request(tmp_path / "s.zarr", episodes=3), synthetic_rollout)["written"] == 1


def test_a_full_disk_stops_the_collection_and_keeps_finished_episodes(ray_session, tmp_path):
    mount = tmp_path / "small"
    mount.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=512k", "tmpfs", str(mount)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({mounted.stderr.decode().strip()})")
    try:
        with pytest.raises(StoreFullError, match="no space left writing episode"):
            collect(request(mount / "s.zarr", episodes=40), synthetic_rollout)
        store = EpisodeStore.open(mount / "s.zarr")
        kept = store.keys() + store.keys("failed")
        assert 0 < len(kept) < 40
        for key in kept:
            assert store.read(key, "images/head").shape == (24, *SHAPES.image)
        assert not [p for p in (mount / "s.zarr" / "staging").iterdir() if p.is_dir()]
    finally:
        subprocess.run(["umount", str(mount)], check=True)


def doorpass(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*DOORPASS, *args], capture_output=True, text=True, timeout=120)


def test_bad_input_gets_one_line_a_nonzero_exit_and_leaves_the_store_as_it_was(tmp_path):
    (tmp_path / "file").write_text("x")
    refused = doorpass("collect", "--store", str(tmp_path / "file" / "s.zarr"), "--episodes", "1")
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert "cannot create store" in refused.stderr

    store = tmp_path / "small.zarr"
    EpisodeStore.open_for_writing(store, StoreShapes.for_images(96, 128), "tiny")
    before = sorted(p.name for p in store.rglob("*"))
    refused = doorpass("collect", "--store", str(store), "--episodes", "1")
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert "96x128 images, not 180x240" in refused.stderr
    assert sorted(p.name for p in store.rglob("*")) == before

    new_store = tmp_path / "new.zarr"
    refused = doorpass("collect", "--store", str(new_store), "--episodes", "1", "--ray-address", "127.0.0.1:9")
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert "cannot reach the Ray cluster at 127.0.0.1:9" in refused.stderr
    assert not new_store.exists()

    refused = doorpass("collect", "--store", str(new_store), "--episodes", "1", "--scenario", "unseen_colors")
    assert refused.returncode == 2 and "scenario 'unseen_colors' is held out for evaluation" in refused.stderr
