"""Pinned behaviour: an expert episode, a collected episode and a training step, bit for bit.

Refactoring the world, the expert or the collector must not change what they record. This test
pins SHA-256 digests of

- one whole expert episode (no cameras) on a seed outside ``TUNING_SEEDS``: every recorded array,
  the stage timeline, the scene and the statistics;
- one collection of two short episodes through ``doorpass collect``'s rollout path (Ray tasks, the
  per-worker rollout, packing, the zarr store on disk) with 24x32 images, read back from the store;
- one optimizer step of the ``state`` diffusion policy on a fixed batch: the loss and the updated
  parameters.

The expected digests were computed from the code of commit 8ad05e7, before the world was split.
Schema version 2 of the store unified three statistics, so the digests leave these out of the
statistics (the arrays and every other statistic are pinned as before):
``joint_limit_steps`` (gone: ``joint_limit_events`` is the one joint-limit count, with the one
margin), ``collision_events`` (now counted by the world's contact accounting over every physics
substep, like ``contact_steps``, rather than sampled at the end of the control step) and
``progress["max_door_angle"]`` (gone: the value is ``stats["max_door_angle"]``). Schema 2 also
added the six hand-to-handle columns at the end of ``privileged``: episodes are pinned on the ten
columns 8ad05e7 recorded, and the training step (whose ``state`` policy reads the longer vector)
was pinned again when they were added.

Print the digests of the code at hand with ``python tests/test_pinned_behaviour.py``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

# At import, before any renderer exists: torch loading triton after an EGL context crashes Mesa.
from doorpass.policy import make_policy
from doorpass.seeding import TUNING_SEEDS

EXPERT_SEED = (13, 0)
"""(collection seed, index) of the expert episode: 416 steps through every stage, a success."""
COLLECTION_SEED = 17
SHORT_RENDERED = ["episode.time_limit=2.0", "images.height=24", "images.width=32"]

EXPECTED_EXPERT = "cf2ac15743c0f2f45251a1aa67fabf6f2086305c085a212870c37276a8d68cbc"
EXPECTED_COLLECTED = "1dc9ea78281a5dcf52a86f95706c14e90b4fed575c61250a56cfd219819124bd"
EXPECTED_TRAIN_LOSS = "0x1.ce29220000000p-2"
EXPECTED_TRAIN_PARAMETERS = "93d13e49e37444420ea04dfde0d1a857c75318cd5469663fb169d185d47a1621"

PINNED_PRIVILEGED_COLUMNS = 10
"""``privileged`` columns as 8ad05e7 recorded them (``door_angle`` .. ``handle_z``)."""

UNIFIED_STATS = ("joint_limit_steps", "collision_events", "progress")
"""Statistics whose definition schema version 2 unified; ``progress`` is pinned without its
``max_door_angle``."""


def _pinned_stats(stats: dict[str, Any]) -> dict[str, Any]:
    pinned = {key: value for key, value in stats.items() if key not in UNIFIED_STATS}
    pinned["progress_flags"] = {key: stats["progress"][key] for key in ("handle_turned", "unlatched", "passed")}
    return pinned


def _episode_digest(episode) -> str:
    digest = hashlib.sha256()
    arrays = {f"images/{camera}": frames for camera, frames in sorted(episode.images.items())}
    arrays.update(
        state=episode.state,
        action=episode.action,
        privileged=episode.privileged[:, :PINNED_PRIVILEGED_COLUMNS],
        timestamp=episode.timestamp,
        stage=episode.stage,
    )
    for name, array in arrays.items():
        array = np.ascontiguousarray(array)
        digest.update(f"{name} {array.dtype.str} {array.shape}\n".encode())
        digest.update(array.tobytes())
    meta = episode.meta.to_json()
    meta["stats"] = _pinned_stats(meta["stats"])
    record = {"meta": meta, "stage_names": list(episode.stage_names)}
    digest.update(json.dumps(record, sort_keys=True).encode())
    return digest.hexdigest()


def expert_digest() -> str:
    from doorpass.expert.rollout import EpisodeRunner
    from doorpass.sim.config import load_sim_config

    runner = EpisodeRunner(load_sim_config("paper"))
    try:
        episode = runner.run("paper", "nominal", *EXPERT_SEED, render=False)
    finally:
        runner.close()
    assert episode.meta.success and episode.steps == 416  # the whole task, not a stub
    return _episode_digest(episode)


def collected_digest(store_path: Path) -> str:
    """Two episodes collected on the joined Ray by one worker (the second reuses its world)."""
    from doorpass.data import EpisodeStore, StoreShapes
    from doorpass.expert.rollout import run_episode
    from doorpass.services.collector.collect import CollectionRequest, collect
    from doorpass.sim.config import load_sim_config

    config = load_sim_config("paper", SHORT_RENDERED)
    request = CollectionRequest(
        store=store_path,
        episodes=2,
        workers=1,
        seed=COLLECTION_SEED,
        preset="paper",
        scenario="nominal",
        sim_config=config,
        shapes=StoreShapes.for_images(config.images.height, config.images.width),
    )
    summary = collect(request, run_episode)
    assert summary["written"] == 2
    store = EpisodeStore.open(store_path)
    keys = store.keys("success") + store.keys("failed")
    return hashlib.sha256("".join(_episode_digest(store.read_episode(key)) for key in sorted(keys)).encode()).hexdigest()


def train_step_digests() -> tuple[str, str]:
    """(loss as ``float.hex``, digest of the parameters) after one AdamW step on a fixed batch."""
    import torch

    from doorpass.services.trainer.config import OptimizerConfig
    from doorpass.services.trainer.optim import build_optimizer
    from policy_inputs import random_batch, random_stats, tiny

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # sums in another order would round differently
    try:
        config = tiny("state")
        torch.manual_seed(0)
        policy = make_policy(config, random_stats(config))
        settings = OptimizerConfig()
        optimizer = build_optimizer(policy.parameters(), settings.lr, settings.betas, settings.weight_decay)
        policy.train()
        loss = policy.compute_loss(random_batch(config, batch_size=4))
        loss.backward()
        optimizer.step()
        digest = hashlib.sha256()
        for name, tensor in sorted(policy.state_dict().items()):
            digest.update(name.encode())
            digest.update(tensor.detach().contiguous().numpy().tobytes())
        return float(loss.detach()).hex(), digest.hexdigest()
    finally:
        torch.set_num_threads(threads)


def test_expert_episode_is_unchanged():
    assert EXPERT_SEED[0] not in TUNING_SEEDS
    assert expert_digest() == EXPECTED_EXPERT


def test_collected_episodes_are_unchanged(tmp_path, ray_session):
    assert COLLECTION_SEED not in TUNING_SEEDS
    assert collected_digest(tmp_path / "demos.zarr") == EXPECTED_COLLECTED


def test_a_worker_reusing_its_world_records_what_a_fresh_one_does():
    """The collector's workers keep their world (model, renderer) between episodes: the episodes
    must not depend on what the worker ran before."""
    from doorpass.expert.rollout import EpisodeRunner, run_episode, worker_runner
    from doorpass.sim.config import load_sim_config

    config = load_sim_config("paper", SHORT_RENDERED)
    reused = [_episode_digest(run_episode(config, "paper", "nominal", COLLECTION_SEED, index)) for index in (1, 0)]
    assert worker_runner(load_sim_config("paper", SHORT_RENDERED)) is worker_runner(config)  # one per config
    fresh = []
    for index in (1, 0):
        runner = EpisodeRunner(config)
        try:
            fresh.append(_episode_digest(runner.run("paper", "nominal", COLLECTION_SEED, index)))
        finally:
            runner.close()
    assert reused == fresh


def test_one_training_step_is_unchanged():
    loss, parameters = train_step_digests()
    assert loss == EXPECTED_TRAIN_LOSS
    assert parameters == EXPECTED_TRAIN_PARAMETERS


if __name__ == "__main__":
    import os
    import sys
    import tempfile

    import ray

    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(Path(__file__).parent))
    print("expert", expert_digest())
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    with tempfile.TemporaryDirectory() as folder:
        print("collected", collected_digest(Path(folder) / "demos.zarr"))
    ray.shutdown()
    print("train", *train_step_digests())
