"""Helpers of the trainer tests (no tests here): synthetic stores written through the real store,
small-config command lines, and reading runs back from MLflow."""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

from doorpass.data import EpisodeStore, StoreShapes
from doorpass.data.synthetic import synthetic_episode

SMALL_IMAGE = (48, 64)
"""Frames of the visual test stores: the cpu-small encoders' input size, so nothing is resized."""

VISUAL_TINY = [
    f"policy_overrides.image_shape=[{SMALL_IMAGE[0]}, {SMALL_IMAGE[1]}]",
    "policy_overrides.encoder.resize_shape=null",
    "policy_overrides.encoder.crop_shape=[40, 56]",
    "policy_overrides.encoder.convnet_channels=[8, 8, 16, 16]",
    "policy_overrides.encoder.group_norm_groups=4",
    "policy_overrides.encoder.feature_dim=16",
    "policy_overrides.down_dims=[16, 32]",
    "policy_overrides.diffusion_step_embed_dim=16",
    "data.num_workers=0",
    "log_every=2",
]
"""``--set`` overrides turning cpu-small into a model that trains a step in well under a second."""

STATE_TINY = [
    "policy_overrides.down_dims=[16, 32]",
    "policy_overrides.diffusion_step_embed_dim=16",
    "data.num_workers=0",
    "log_every=2",
]
"""``--set`` overrides for a small ``state`` preset model."""


def write_store(path: Path, episodes: int, steps: int = 24, image: tuple[int, int] = SMALL_IMAGE, seed: int = 0) -> Path:
    """A store at ``path`` with ``episodes`` successful synthetic episodes of ``steps`` steps."""
    store = EpisodeStore.open_for_writing(path, StoreShapes.for_images(*image), preset="test")
    for index in range(episodes):
        store.write(synthetic_episode(seed, index, steps=steps, image_size=image))
    return path


def sets(overrides: list[str]) -> list[str]:
    """``["a=1", "b=2"]`` -> ``["--set", "a=1", "--set", "b=2"]``."""
    return [item for override in overrides for item in ("--set", override)]


def run_cli(args: list[str], tracking_uri: str, cwd: Path, timeout: float = 180) -> subprocess.CompletedProcess:
    """``doorpass ARGS --tracking-uri URI --json`` in a subprocess with one thread per library."""
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    command = [sys.executable, "-m", "doorpass.cli", *args, "--tracking-uri", tracking_uri, "--json"]
    return subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def run_here(args: list[str], tracking_uri: str, cwd: Path) -> dict:
    """``doorpass ARGS --tracking-uri URI --json`` in this process, in ``cwd`` (its ``work/``
    folder goes there): the JSON summary. For commands a test only needs the result of; it saves
    the seconds a new process spends importing torch and MLflow."""
    from doorpass.cli import main

    printed = io.StringIO()
    with contextlib.chdir(cwd), contextlib.redirect_stdout(printed):
        code = main([*args, "--tracking-uri", tracking_uri, "--json"])
    assert code == 0, f"doorpass {' '.join(args)} exited {code}"
    return json.loads(printed.getvalue().strip().splitlines()[-1])


def window_ids(batch: dict) -> set[bytes]:
    """One identity per window of a ``state`` batch: its state and action values."""
    return {s.numpy().tobytes() + a.numpy().tobytes() for s, a in zip(batch["state"], batch["action"])}


def first_step_by_hand(store: Path, batch_size: int, workers: int, overrides: list[str]) -> tuple[list, list, list]:
    """What each rank of a ``state`` run with ``workers`` Ray Train workers and a global batch of
    ``batch_size`` does at its first step, computed in this process: from the run's initial weights,
    its rank's shard of the first batch and its rank's seed, each rank's loss (float), gradient (every
    trainable parameter, flattened: (P,) float32) and windows (``window_ids``)."""
    import torch

    from doorpass.policy.normalize import stats_from_json, stats_to_json
    from doorpass.policy.registry import make_policy
    from doorpass.services.trainer.config import load_train_config, resolve_policy_config
    from doorpass.services.trainer.data import batches, normalization_stats, select_episodes, training_windows
    from doorpass.services.trainer.loop import rank_seed

    config = load_train_config("state", [f"batch_size={batch_size}", *overrides])
    policy_config = resolve_policy_config(config)
    episodes = select_episodes(str(store), config)
    windows = training_windows(store, episodes.keys, policy_config)
    stats = stats_from_json(stats_to_json(normalization_stats(windows, episodes)))  # as the job carries them
    losses, grads, shards = [], [], []
    for rank in range(workers):
        torch.manual_seed(config.seed)
        policy = make_policy(policy_config, stats).train()
        torch.manual_seed(rank_seed(config.seed, rank))
        shard = batches(windows, batch_size // workers, config.data.num_workers, config.data.prefetch_factor,
                        seed=config.seed, rank=rank, world_size=workers)  # fmt: skip
        batch = next(shard)
        loss = policy.compute_loss(batch)
        loss.backward()
        losses.append(loss.item())
        grads.append(torch.cat([p.grad.flatten() for p in policy.parameters() if p.requires_grad]))
        shards.append(window_ids(batch))
    return losses, grads, shards


def summary_of(process: subprocess.CompletedProcess) -> dict:
    """The JSON summary on the last stdout line of a finished ``doorpass ... --json``."""
    assert process.returncode == 0, process.stderr[-3000:]
    return json.loads(process.stdout.strip().splitlines()[-1])
