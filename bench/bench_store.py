"""What storing an episode costs against producing it, and how fast training windows read back.

    MUJOCO_GL=egl .venv/bin/python bench/bench_store.py [--episodes 2] [--preset paper]

Runs real expert rollouts (``doorpass.expert.rollout.run_episode``, rendering on) in this
process, then for each episode: packing it (zarr compression, done in the rollout worker by the
collector) and committing it to a store (done by the single writer), each as a fraction of the
rollout's own time, the baseline measured in the same run. Then reads random training windows
(T_o = 3 frames of each camera, T_p = 16 actions) back from the store (``EpisodeStore.read``:
frames straight from the shard files), against the same windows through zarr's own reads and cut
from arrays already in memory.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")

import numpy as np

from doorpass.data import EpisodeStore, StoreShapes, episode_key
from doorpass.data.episode_io import pack_episode
from doorpass.expert.rollout import run_episode
from doorpass.layout import CAMERAS
from doorpass.sim.config import load_sim_config

OBS_STEPS, HORIZON = 3, 16


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--windows", type=int, default=300)
    args = parser.parse_args()

    sim = load_sim_config(args.preset)
    shapes = StoreShapes.for_images(sim.images.height, sim.images.width)
    store = EpisodeStore.open_for_writing(os.path.join(tempfile.mkdtemp(), "bench.zarr"), shapes, args.preset)
    rollout_s = pack_s = commit_s = 0.0
    raw = stored = steps = 0
    episodes = []
    for index in range(args.episodes):
        started = time.perf_counter()
        episode = run_episode(sim, args.preset, "nominal", 0, index, render=True)
        rollout = time.perf_counter() - started
        packed = pack_episode(episode, {"rollout_seconds": rollout})
        result = store.commit(packed)
        rollout_s += rollout
        pack_s += packed.pack_seconds
        commit_s += result.commit_seconds
        raw, stored, steps = raw + result.raw_bytes, stored + result.stored_bytes, steps + result.steps
        episodes.append(episode)
        print(
            f"episode {index}: {episode.steps} steps, success={episode.meta.success}: rollout {rollout:.2f} s, "
            f"pack {packed.pack_seconds:.3f} s, commit {result.commit_seconds:.4f} s"
        )
    print(f"rollout (baseline)      {rollout_s / steps * 1e3:7.2f} ms/step")
    for label, seconds in (("pack (in the worker)", pack_s), ("commit (the writer)", commit_s)):
        print(f"{label:23s} {seconds / steps * 1e3:7.2f} ms/step = {100 * seconds / rollout_s:5.1f} % of rollout")
    print(f"store total             {100 * (pack_s + commit_s) / rollout_s:5.1f} % of rollout time (target < 10 %)")
    print(f"one writer serves       {rollout_s / commit_s:7.0f} rollout workers before committing is its bottleneck")
    print(f"compression ratio       {raw / stored:7.1f}  ({raw / 2**20:.0f} MiB -> {stored / 2**20:.1f} MiB)")

    keys = [episode_key(e.meta.collection_seed, e.meta.index) for e in episodes]  # keys[e] is episodes[e]
    reader = EpisodeStore.open(store.path)
    rng = np.random.default_rng(0)
    picks = []
    for _ in range(args.windows):
        e = int(rng.integers(len(keys)))
        picks.append((e, int(rng.integers(0, reader.steps(keys[e]) - HORIZON))))

    def from_store(e: int, start: int) -> None:
        key = keys[e]
        for camera in CAMERAS:
            reader.read(key, f"images/{camera}", start, start + OBS_STEPS)
        reader.read(key, "state", start, start + OBS_STEPS)
        reader.read(key, "action", start, start + HORIZON)

    def through_zarr(e: int, start: int) -> None:
        key = keys[e]
        for camera in CAMERAS:
            reader.array(key, f"images/{camera}")[start : start + OBS_STEPS]
        reader.read(key, "state", start, start + OBS_STEPS)
        reader.read(key, "action", start, start + HORIZON)

    def from_memory(e: int, start: int) -> None:
        episode = episodes[e]
        for camera in CAMERAS:
            np.array(episode.images[camera][start : start + OBS_STEPS])
        np.array(episode.state[start : start + OBS_STEPS])
        np.array(episode.action[start : start + HORIZON])

    readers = (("in memory (baseline)", from_memory), ("store, zarr's reads", through_zarr), ("store", from_store))
    for name, read in readers:
        started = time.perf_counter()
        for e, start in picks:
            read(e, start)
        print(f"windows {name:21s} {len(picks) / (time.perf_counter() - started):9.0f} windows/s (one process)")


if __name__ == "__main__":
    main()
