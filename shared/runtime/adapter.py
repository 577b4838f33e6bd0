"""The one way from the environment's observations to a policy's inputs, and back to actions.

The environment (``doorpass/DoorPass-v0``, or a robot speaking its layout) hands out one
(H, W, 3) uint8 frame per camera, the (20,) state and, through ``info["privileged"]``, the (10,)
privileged state. A policy takes one observation ``{"images": {camera: (3, H, W) uint8},
"state": (20,), "privileged": (10,)}`` per control step (:mod:`doorpass.policy.base`), keeps the
last T_o of them (the first repeated at an episode's start, exactly as training windows are
edge-padded) and executes T_a actions of each predicted chunk. :class:`PolicyAdapter` converts
both ways and clamps the action to the robot's limits.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np
import torch

from doorpass.errors import DoorpassError
from doorpass.layout import STATE_NAMES
from doorpass.policy.base import Policy
from doorpass.policy.config import PolicyConfig
from doorpass.runtime.predictor import PolicyModeError


class PolicyFitError(DoorpassError):
    """The policy needs cameras, an image size or inputs the environment does not provide."""


def policy_observation(
    config: PolicyConfig, observation: Mapping[str, np.ndarray], privileged: np.ndarray | None
) -> dict[str, object]:
    """One policy observation (no batch or time axis) from one environment observation.

    ``observation``: ``{camera: (H, W, 3) uint8, "state": (20,) float32}``; ``privileged``: (10,)
    float32 (``info["privileged"]``), needed only when ``config.use_privileged``.
    """
    result: dict[str, object] = {"state": torch.as_tensor(np.asarray(observation["state"], dtype=np.float32))}
    if config.use_privileged:
        if privileged is None:
            raise PolicyFitError("the policy conditions on the privileged state, and none was given")
        result["privileged"] = torch.as_tensor(np.asarray(privileged, dtype=np.float32))
    if config.cameras:
        result["images"] = {
            camera: torch.from_numpy(np.ascontiguousarray(observation[camera])).permute(2, 0, 1)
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
    """Drives a robot (simulated or real) with an eval-mode policy, one control step at a time.

    Args:
        policy: a policy in eval mode (:func:`doorpass.runtime.load_for_inference` gives one).
        action_low, action_high: (17,) bounds every action is clamped to.
    """

    def __init__(self, policy: Policy, action_low: np.ndarray, action_high: np.ndarray) -> None:
        if policy.training:
            raise PolicyModeError(
                "the policy is in training mode (random crops, dropout): load it with "
                "doorpass.runtime.load_for_inference or call policy.eval()"
            )
        self.policy = policy
        self.low = np.asarray(action_low, dtype=np.float32)
        self.high = np.asarray(action_high, dtype=np.float32)
        self.generator = torch.Generator()
        """CPU generator of the diffusion noise, re-seeded by :meth:`reset`."""
        self.chunk_seconds: list[float] = []
        """Wall time of every control step that predicted a new chunk, this episode, s."""

    def reset(self, seed: int) -> None:
        """Start an episode: forget the history and queued actions, seed the sampling noise."""
        self.policy.reset()
        self.generator.manual_seed(seed)
        self.chunk_seconds = []

    def act(self, observation: Mapping[str, np.ndarray], privileged: np.ndarray | None = None) -> np.ndarray:
        """(17,) float32 action for this control step, clamped to the bounds.

        ``observation`` and ``privileged`` as in :func:`policy_observation`.
        """
        if self.policy.training:
            raise PolicyModeError("the policy was switched to training mode during an episode")
        obs = policy_observation(self.policy.config, observation, privileged)
        chunks = self.policy.chunks_predicted
        started = time.perf_counter()
        action = self.policy.select_action(obs, self.generator)
        if self.policy.chunks_predicted != chunks:
            self.chunk_seconds.append(time.perf_counter() - started)
        return np.clip(action.detach().to("cpu", torch.float32).numpy(), self.low, self.high)


