"""Which episodes a run trains on, their training windows, and the loader that feeds them.

The episode set is read from the store when a run starts (or resumes) and again at every checkpoint,
so a run trains on a store that is still being collected into, in a directory or on object storage
(``s3://bucket/prefix``, ``docs/store.md``); its fingerprint is logged with the
run each time it changes. Normalization statistics are computed once, when a run starts from
scratch, and then travel inside the model.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from doorpass.data import EpisodeStore, StoreError, parse_key
from doorpass.data.location import store_location
from doorpass.data.windows import WindowDataset
from doorpass.errors import DoorpassError
from doorpass.policy.config import PolicyConfig
from doorpass.policy.normalize import FeatureStats, StatsError
from doorpass.services.trainer.config import TrainConfig
from doorpass.tracking import COLLECTION_SEEDS_TAG, DATASET_STORE_TAG


class TrainingDataError(DoorpassError):
    """The store is missing, too small, or its episodes do not fit the policy being trained."""


@dataclass(frozen=True)
class EpisodeSet:
    """The episodes of one store a run trains on."""

    store: str
    """The store's absolute path or ``s3://`` URL (:func:`doorpass.data.location.store_location`)."""
    keys: tuple[str, ...]
    fingerprint: str
    steps: int
    """Control steps summed over the episodes."""


def select_episodes(store_path: str, config: TrainConfig) -> EpisodeSet:
    """The training episodes of the store at ``store_path``.

    Raises :class:`TrainingDataError` naming the problem: no store there, or fewer episodes than
    ``data.min_episodes``.
    """
    try:
        store = EpisodeStore.open(store_path)
    except StoreError as error:
        raise TrainingDataError(str(error)) from None
    keys = store.keys("success")  # the expert's failures are kept apart and never trained on
    if len(keys) < config.data.min_episodes:
        raise TrainingDataError(
            f"store {store_path} holds {len(keys)} successful episodes; training needs at least "
            f"{config.data.min_episodes} (data.min_episodes)"
        )
    steps = sum(store.steps(key) for key in keys)
    return EpisodeSet(store_location(store_path), tuple(keys), store.fingerprint(keys), steps)


def dataset_tags(episodes: EpisodeSet) -> dict[str, Any]:
    """MLflow tags naming the data a run trains on."""
    return {
        DATASET_STORE_TAG: episodes.store,
        "doorpass.dataset.fingerprint": episodes.fingerprint,
        "doorpass.dataset.episodes": len(episodes.keys),
        "doorpass.dataset.steps": episodes.steps,
        COLLECTION_SEEDS_TAG: json.dumps(sorted({parse_key(key)[0] for key in episodes.keys})),
    }


def training_windows(store: str | Path, keys: Sequence[str], policy: PolicyConfig) -> WindowDataset:
    """The policy helper's window dataset over episodes ``keys`` of ``store``; it refuses frames or
    vectors of other sizes than ``policy`` takes, and episodes too short for one window."""
    return WindowDataset(EpisodeStore.open(store), policy, keys)


def normalization_stats(windows: WindowDataset, episodes: EpisodeSet) -> dict[str, FeatureStats]:
    """The windows' statistics; names the first episode holding NaN or infinite values, if any."""
    try:
        return windows.stats()
    except StatsError:
        store = EpisodeStore.open(episodes.store)
        names = ("state", "action", "privileged") if windows.config.use_privileged else ("state", "action")
        for key in episodes.keys:
            for name in names:
                if not np.isfinite(store.read(key, name)).all():
                    raise TrainingDataError(
                        f"episode {key} of store {episodes.store} holds NaN or infinite '{name}' values"
                    ) from None
        raise


def batches(
    dataset: WindowDataset,
    batch_size: int,
    num_workers: int,
    prefetch_factor: int,
    seed: int,
    start_step: int = 0,
    rank: int = 0,
    world_size: int = 1,
) -> Iterator[dict]:
    """Endless shuffled batches of ``dataset`` from step ``start_step`` on; rank ``rank`` of
    ``world_size`` sees its own share.

    Each pass is a new permutation drawn from (``seed``, pass number), split evenly across ranks;
    the last incomplete batch of a pass is dropped so every step has ``batch_size`` windows. The
    order depends on the step alone, so a resumed run sees the batches an uninterrupted one would.
    """
    if len(dataset) < batch_size * world_size:
        raise TrainingDataError(
            f"the {len(dataset.keys)} episodes give {len(dataset)} training windows, "
            f"fewer than one batch of {batch_size}"
            + (f" per worker x {world_size} workers" if world_size > 1 else "")
            + ": collect more episodes or lower --batch-size"
        )
    sampler = _ShardedShuffle(len(dataset), seed, rank, world_size)
    per_pass = len(sampler) // batch_size
    sampler.pass_number, skipped_batches = divmod(start_step, per_pass)
    sampler.skip = skipped_batches * batch_size
    loader = torch.utils.data.DataLoader(
        dataset,
        batch_size=batch_size,
        sampler=sampler,
        drop_last=True,
        num_workers=num_workers,
        prefetch_factor=prefetch_factor if num_workers > 0 else None,
        persistent_workers=num_workers > 0,
        # a store whose client cannot be forked: workers start from a fresh forkserver process
        multiprocessing_context=None if dataset.store.files.fork_safe or num_workers == 0 else "forkserver",
        pin_memory=torch.cuda.is_available(),
        generator=torch.Generator().manual_seed(seed),  # worker seeds; keeps the global RNG untouched
    )
    while True:
        yield from loader
        sampler.next_pass()


class _ShardedShuffle(torch.utils.data.Sampler[int]):
    """Indices of one pass: a permutation of (seed, pass), this rank's every ``world_size``-th entry,
    less the first ``skip`` of them (the part of a pass a resumed run already trained on)."""

    def __init__(self, size: int, seed: int, rank: int, world_size: int):
        self.size, self.seed, self.rank, self.world_size = size, seed, rank, world_size
        self.pass_number = 0
        self.skip = 0

    def next_pass(self) -> None:
        self.pass_number += 1
        self.skip = 0

    def __iter__(self) -> Iterator[int]:
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + self.pass_number)
        order = torch.randperm(self.size, generator=generator)
        usable = self.size - self.size % self.world_size
        return iter(order[self.rank : usable : self.world_size][self.skip :].tolist())

    def __len__(self) -> int:
        return self.size // self.world_size - self.skip
