"""The one way from the environment's observations to a policy's inputs, and back to actions.

The environment (``doorpass/DoorPass-v0``, or a robot speaking its layout) hands out one
(H, W, 3) uint8 frame per camera, the (20,) state and, through ``info["privileged"]``, the (16,)
privileged state. A :class:`doorpass.runtime.ChunkPredictor` takes one observation ``{"images":
{camera: (3, H, W) uint8}, "state": (20,), "privileged": (16,)}`` per control step, keeps the last
T_o of them (the first repeated at an episode's start, exactly as training windows are
edge-padded) and predicts chunks; :class:`PolicyAdapter` converts both ways, executes T_a actions
of each chunk and clamps them to the robot's limits.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Mapping

import numpy as np
import torch

from doorpass.errors import DoorpassError
from doorpass.layout import STATE_NAMES
from doorpass.policy.config import PolicyConfig
from doorpass.runtime.ensemble import TemporalEnsemble
from doorpass.runtime.predictor import ChunkPredictor


class PolicyFitError(DoorpassError):
    """The policy needs cameras, an image size or inputs the environment does not provide."""


def policy_observation(
    config: PolicyConfig, observation: Mapping[str, np.ndarray], privileged: np.ndarray | None
) -> dict[str, object]:
    """One policy observation (no batch or time axis) from one environment observation; a copy, so
    the environment may reuse its buffers while a predictor keeps the observation.

    ``observation``: ``{camera: (H, W, 3) uint8, "state": (20,) float32}``; ``privileged``: (16,)
    float32 (``info["privileged"]``), needed only when ``config.use_privileged``.
    """
    result: dict[str, object] = {"state": torch.tensor(np.asarray(observation["state"], dtype=np.float32))}
    if config.use_privileged:
        if privileged is None:
            raise PolicyFitError("the policy conditions on the privileged state, and none was given")
        result["privileged"] = torch.tensor(np.asarray(privileged, dtype=np.float32))
    if config.cameras:
        result["images"] = {
            camera: torch.tensor(np.asarray(observation[camera], dtype=np.uint8)).permute(2, 0, 1)
            for camera in config.cameras
        }
    return result


def check_fits(config: PolicyConfig, cameras: Mapping[str, tuple[int, ...]], state_dim: int) -> None:
    """Raise :class:`PolicyFitError` unless the environment's ``cameras`` ({name: (H, W, 3)}) and
    ``state_dim`` are what ``config`` takes."""
    if state_dim != len(STATE_NAMES):
        raise PolicyFitError(f"the environment's state has {state_dim} entries; the policy reads {len(STATE_NAMES)}")
    for camera in config.cameras:
        if camera not in cameras:
            raise PolicyFitError(
                f"the policy needs camera '{camera}', which the environment does not render "
                f"(it renders: {', '.join(cameras) or 'none'})"
            )
        shape = tuple(cameras[camera][:2])
        if shape != tuple(config.image_shape):
            raise PolicyFitError(
                f"camera '{camera}' gives {shape[0]}x{shape[1]} frames; the policy was trained on "
                f"{config.image_shape[0]}x{config.image_shape[1]}"
            )


class PolicyAdapter:
    """Drives a robot (simulated or real) with a chunk predictor, one control step at a time.

    Every step's observation goes to the predictor once (:meth:`ChunkPredictor.observe`); a chunk
    is predicted when the queue of T_a actions (from ``config.current_index``) runs empty, and the
    predictor is told after each step how many observations away the next chunk is
    (:meth:`ChunkPredictor.prepare`); ACT with ``temporal_ensemble_coeff`` predicts every step
    (:class:`TemporalEnsemble` averages the overlapping chunks). Every action is clamped to the
    robot's limits.

    Args:
        predictor: the model (:func:`doorpass.runtime.load_predictor` gives one).
        action_low, action_high: (17,) bounds every action is clamped to.
    """

    def __init__(self, predictor: ChunkPredictor, action_low: np.ndarray, action_high: np.ndarray) -> None:
        self.predictor = predictor
        self.config = predictor.config
        self.low = np.asarray(action_low, dtype=np.float32)
        self.high = np.asarray(action_high, dtype=np.float32)
        self.generator = torch.Generator()
        """CPU generator of the diffusion noise, re-seeded by :meth:`reset`."""
        coeff = getattr(self.config, "temporal_ensemble_coeff", None)
        self.ensemble = TemporalEnsemble(coeff) if coeff is not None else None
        self._queue: deque[np.ndarray] = deque()
        self.chunk_seconds: list[float] = []
        """Wall time of every control step that predicted a new chunk (its observe included), this episode, s."""

    def reset(self, seed: int) -> None:
        """Start an episode: forget the history and queued actions, seed the sampling noise."""
        self.predictor.reset()
        self._queue.clear()
        if self.ensemble is not None:
            self.ensemble.reset()
        self.generator.manual_seed(seed)
        self.chunk_seconds = []

    def act(self, observation: Mapping[str, np.ndarray], privileged: np.ndarray | None = None) -> np.ndarray:
        """(17,) float32 action for this control step, clamped to the bounds.

        ``observation`` and ``privileged`` as in :func:`policy_observation`.
        """
        started = time.perf_counter()
        self.predictor.observe(policy_observation(self.config, observation, privileged))
        now = self.config.current_index
        if self.ensemble is not None:
            action = self.ensemble.update(self.predictor.predict(self.generator)[now:])
            self.chunk_seconds.append(time.perf_counter() - started)
        else:
            if not self._queue:
                chunk = self.predictor.predict(self.generator)
                self._queue.extend(chunk[now : now + self.config.n_action_steps])
                self.chunk_seconds.append(time.perf_counter() - started)
            action = self._queue.popleft()
            self.predictor.prepare(len(self._queue) + 1)
        return np.clip(action, self.low, self.high)
