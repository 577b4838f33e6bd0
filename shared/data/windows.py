"""Training windows cut from episodes, with the diffusion_policy sampler's edge padding.

A window is ``horizon`` (T_p) consecutive steps of one episode; its first ``n_obs_steps`` (T_o)
steps give the observation and all T_p steps give the action, so the window's current step (the
last observed one) is at index T_o - 1. Windows may start up to T_o - 1 steps before an episode and
end up to T_a - 1 steps after it; the missing steps repeat the episode's first or last step and are
flagged in ``action_is_pad``. No window crosses from one episode into another.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from doorpass.data.store import EpisodeStore
from doorpass.errors import DoorpassError
from doorpass.layout import ACTION_NAMES, PRIVILEGED_NAMES, STATE_NAMES, position_action_pairs
from doorpass.policy.config import PolicyConfig
from doorpass.policy.normalize import FeatureStats


class WindowError(DoorpassError):
    """A store cannot feed a policy: no episode long enough for one window, or cameras, image size or
    vector layouts other than the policy's."""


@dataclass(frozen=True)
class WindowLayout:
    """Window length and edge padding: T_p steps, T_o - 1 before, T_a - 1 after an episode."""

    n_obs_steps: int
    horizon: int
    n_action_steps: int

    @classmethod
    def of(cls, config: PolicyConfig) -> "WindowLayout":
        return cls(config.n_obs_steps, config.horizon, config.n_action_steps)

    @property
    def pad_before(self) -> int:
        return self.n_obs_steps - 1

    @property
    def pad_after(self) -> int:
        return self.n_action_steps - 1

    def starts(self, length: int) -> np.ndarray:
        """(N,) first steps (may be negative) of the windows of an episode of ``length`` steps."""
        return np.arange(-self.pad_before, length - self.horizon + self.pad_after + 1)

    def steps(self, start: int, length: int) -> tuple[np.ndarray, np.ndarray]:
        """(T_p,) episode steps of the window starting at ``start`` (clipped to the episode) and
        (T_p,) bool, True where a step was padded."""
        wanted = np.arange(start, start + self.horizon)
        return np.clip(wanted, 0, length - 1), (wanted < 0) | (wanted >= length)


def window_index(lengths: Sequence[int], layout: WindowLayout) -> np.ndarray:
    """(N, 2) int64 rows (episode position in ``lengths``, window start) of every window."""
    rows = []
    for episode, length in enumerate(lengths):
        starts = layout.starts(length)
        rows.append(np.stack([np.full(len(starts), episode), starts], axis=1))
    return np.concatenate(rows).astype(np.int64) if rows else np.zeros((0, 2), dtype=np.int64)


class WindowDataset(Dataset):
    """Training samples of a policy from an :class:`EpisodeStore`, one per window.

    A sample is a training batch of :mod:`doorpass.policy.base` without the batch axis:
    ``images`` {camera: (T_o, 3, H, W) uint8}, ``state`` (T_o, D_s), ``privileged`` (T_o, D_p) when
    the config uses it, ``action`` (T_p, D_a), ``action_is_pad`` (T_p,) bool; real units. The vector
    arrays of the chosen episodes are read once; frames are read per sample.
    """

    def __init__(self, store: EpisodeStore, config: PolicyConfig, keys: Sequence[str] | None = None) -> None:
        self.store = store
        self.config = config
        self.layout = WindowLayout.of(config)
        self.keys = list(store.keys() if keys is None else keys)
        _check_store_fits(store, config)
        if not self.keys:
            raise WindowError(f"store {store.path} has no successful episodes to train on")
        vectors = ("state", "action", "privileged") if config.use_privileged else ("state", "action")
        self._vectors = [{name: store.read(key, name) for name in vectors} for key in self.keys]
        self._lengths = [int(v["state"].shape[0]) for v in self._vectors]
        self.index = window_index(self._lengths, self.layout)
        if len(self.index) == 0:
            raise WindowError(
                f"store {store.path}: no episode is long enough for one window of {self.layout.horizon} steps"
            )

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict[str, object]:
        return self.__getitems__([i])[0]

    def __getitems__(self, indices: Sequence[int]) -> list[dict[str, object]]:
        """The samples of windows ``indices``. A DataLoader fetches a whole batch this way, so the
        frames of all its windows are read at once (:meth:`EpisodeStore.read_many`): on object
        storage a batch then waits for a few round trips, not one per frame chunk."""
        samples, reads, places = [], [], []
        for i in indices:
            episode, start = (int(v) for v in self.index[i])
            steps, is_pad = self.layout.steps(start, self._lengths[episode])
            obs_steps = steps[: self.layout.n_obs_steps]
            vectors = self._vectors[episode]
            sample: dict[str, object] = {
                "state": torch.from_numpy(vectors["state"][obs_steps]),
                "action": torch.from_numpy(vectors["action"][steps]),
                "action_is_pad": torch.from_numpy(is_pad),
            }
            if self.config.use_privileged:
                sample["privileged"] = torch.from_numpy(vectors["privileged"][obs_steps])
            first, last = int(obs_steps[0]), int(obs_steps[-1])
            for camera in self.config.cameras:
                reads.append((self.keys[episode], f"images/{camera}", first, last + 1))
                places.append((sample, camera, obs_steps - first))
            samples.append(sample)
        for (sample, camera, offsets), frames in zip(places, self.store.read_many(reads)):
            images = sample.setdefault("images", {})
            images[camera] = torch.from_numpy(frames[offsets]).permute(0, 3, 1, 2)  # type: ignore[index]
        return samples

    def stats(self) -> dict[str, FeatureStats]:
        """Statistics of state, action (and privileged) over every step of the chosen episodes.

        With ``config.relative_positions`` the action statistics are those of what the policy
        learns: every window's chunk, its lift and joint targets less their measured positions at
        the window's current step.
        """
        stats = {
            name: FeatureStats.from_array(np.concatenate([v[name] for v in self._vectors]))
            for name in self._vectors[0]
        }
        if self.config.relative_positions:
            stats["action"] = FeatureStats.from_array(self._relative_chunks().reshape(-1, len(ACTION_NAMES)))
        return stats

    def _relative_chunks(self) -> np.ndarray:
        """(N, T_p, D_a) every window's actions with lift and joint targets relative to the current step."""
        action_index, state_index = position_action_pairs()
        chunks = []
        for episode, vectors in enumerate(self._vectors):
            length = self._lengths[episode]
            starts = self.index[self.index[:, 0] == episode, 1]
            steps = np.clip(starts[:, None] + np.arange(self.layout.horizon), 0, length - 1)  # (N, T_p)
            current = np.clip(starts + self.layout.n_obs_steps - 1, 0, length - 1)  # (N,)
            chunk = vectors["action"][steps].astype(np.float64)  # (N, T_p, D_a)
            chunk[:, :, list(action_index)] -= vectors["state"][current][:, None, list(state_index)]
            chunks.append(chunk)
        return np.concatenate(chunks)


def _check_store_fits(store: EpisodeStore, config: PolicyConfig) -> None:
    shapes = store.shapes
    missing = [c for c in config.cameras if c not in shapes.cameras]
    if missing:
        raise WindowError(f"store {store.path} has no camera '{missing[0]}' (has: {', '.join(shapes.cameras)})")
    if config.cameras and tuple(shapes.image[:2]) != tuple(config.image_shape):
        raise WindowError(
            f"store {store.path} holds {shapes.image[0]}x{shapes.image[1]} images; the policy config expects "
            f"{config.image_shape[0]}x{config.image_shape[1]} (set image_shape or use another store)"
        )
    layouts = {"state": STATE_NAMES, "action": ACTION_NAMES}
    if config.use_privileged:
        layouts["privileged"] = PRIVILEGED_NAMES
    for name, expected in layouts.items():
        stored = tuple(getattr(shapes, f"{name}_names"))
        if stored != expected:
            raise WindowError(
                f"store {store.path} lays out {name} as {list(stored)}; this doorpass's policies read {list(expected)}"
            )
