"""Chunk predictors: an observation stream in, action chunks out; what every consumer of a model drives.

The evaluator's rollouts, the gateway and the simulated robot all hold a :class:`ChunkPredictor`
and never a bare :class:`doorpass.policy.base.Policy`: they :meth:`~ChunkPredictor.observe` each
control step's observation once and ask for a :meth:`~ChunkPredictor.predict` when they need a new
chunk. Implementations differ only in how fast they compute the same chunk.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from doorpass.errors import DoorpassError
from doorpass.policy.base import Policy
from doorpass.policy.config import PolicyConfig


class PolicyModeError(DoorpassError):
    """A policy in training mode (random crops, dropout, raw weights) was handed to inference."""


class NoObservationError(DoorpassError):
    """A chunk was asked for before any observation of the episode."""


def require_eval(policy: Policy) -> None:
    """Raise :class:`PolicyModeError` unless ``policy`` is in eval mode."""
    if policy.training:
        raise PolicyModeError(
            "the policy is in training mode (random crops, dropout): load it with "
            "doorpass.runtime.load_for_inference or call policy.eval()"
        )


class ChunkPredictor(ABC):
    """T_o-step observation history -> (T_p, D_a) action chunk, real units.

    ``config`` is the policy's config (cameras, image shape, T_o, T_p, T_a, ``current_index``).
    """

    config: PolicyConfig

    @abstractmethod
    def reset(self) -> None:
        """Forget the observation history (an episode starts)."""

    @abstractmethod
    def observe(self, observation: Mapping[str, Any]) -> None:
        """Add one control step's observation (no batch or time axis), as
        :func:`doorpass.runtime.policy_observation` builds it: ``{"images": {camera: (3, H, W)
        uint8}, "state": (D_s,) float32, "privileged": (D_p,) float32}``. The first observation
        after :meth:`reset` stands for the T_o - 1 steps before it too, as training pads windows.
        The predictor may keep the observation's tensors until they leave the window: do not
        change them afterwards."""

    @abstractmethod
    def predict(self, generator: torch.Generator | None = None) -> np.ndarray:
        """(T_p, D_a) float32 chunk for the last T_o observations; row ``config.current_index`` is
        the action for the latest observation. ``generator`` (CPU) draws any sampling noise."""

    def prepare(self, observations_ahead: int) -> None:
        """Do now what of the next chunk the observations so far allow, given that :meth:`predict`
        comes after ``observations_ahead`` more :meth:`observe` calls (0: before any), so that
        work leaves the moment the chunk is waited for. A hint: :meth:`predict` returns the same
        chunk whether or not, or however wrongly, it was given; the default does nothing."""


class TorchPredictor(ChunkPredictor):
    """The plain eager model: every chunk re-encodes the whole T_o history.

    Args:
        policy: an eval-mode policy (:func:`doorpass.runtime.load_for_inference` gives one).
    """

    def __init__(self, policy: Policy) -> None:
        require_eval(policy)
        self.policy = policy
        self.config = policy.config
        self._history: deque[Mapping[str, Any]] = deque(maxlen=policy.config.n_obs_steps)

    def reset(self) -> None:
        self._history.clear()

    def observe(self, observation: Mapping[str, Any]) -> None:
        if not self._history:
            self._history.extend([observation] * self.config.n_obs_steps)
        else:
            self._history.append(observation)

    @torch.no_grad()
    def predict(self, generator: torch.Generator | None = None) -> np.ndarray:
        require_eval(self.policy)
        if not self._history:
            raise NoObservationError("predict() before any observe(): there is no observation to act on")
        chunk = self.policy.predict_chunk(self.history_batch(), generator)[0]
        return chunk.detach().to("cpu", torch.float32).numpy()

    def history_batch(self) -> dict[str, Any]:
        """The last T_o observations as a B = 1 observation batch on the policy's device."""
        steps = list(self._history)
        device = self.policy.normalizer.state_offset.device
        batch: dict[str, Any] = {"state": _stack(steps, "state", device, torch.float32)}
        if self.config.use_privileged:
            batch["privileged"] = _stack(steps, "privileged", device, torch.float32)
        if self.config.cameras:
            batch["images"] = {
                camera: torch.stack([torch.as_tensor(o["images"][camera]) for o in steps])[None].to(device)
                for camera in self.config.cameras
            }
        return batch


def _stack(steps: list[Mapping[str, Any]], key: str, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    return torch.stack([torch.as_tensor(o[key]) for o in steps])[None].to(device, dtype)
