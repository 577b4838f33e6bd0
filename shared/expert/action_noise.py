"""Noise injected into the expert's executed actions while its clean actions are recorded (DART).

A policy cloned from clean demonstrations only ever sees the expert's own states; its first small
mistakes take it where no demonstration shows what to do, and the errors compound (Laskey et al.,
"DART: Noise Injection for Robust Imitation Learning", CoRL 2017). Here the world executes
``expert action + noise`` while the episode records the expert's action: since the expert
re-plans from the perturbed state every step (the MPC from the measured base pose; the IK's joint
targets stay on its own path), each recorded label is the correction back toward the task.

The noise is an Ornstein-Uhlenbeck process per action dimension (correlated over
``correlation_time``, so it moves the robot off its path rather than jittering in place), scaled per
episode by a factor drawn uniformly from [0, 1]: a collection holds clean and perturbed episodes
alike. Grippers are never perturbed. Everything is drawn from the episode's scene seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from doorpass.layout import ACTION_NAMES


@dataclass
class ActionNoiseConfig:
    """Standard deviations of the injected noise at ``scale = 1`` (SI units), and its correlation."""

    scale: float = 0.0
    """Multiplier of every standard deviation below; 0 injects nothing (the paper's data)."""
    base_v: float = 0.04
    """Forward speed command, m/s."""
    base_omega: float = 0.08
    """Turning rate command, rad/s."""
    lift: float = 0.01
    """Lift target, m."""
    arm_joint: float = 0.02
    """Each arm joint target, rad."""
    correlation_time: float = 0.5
    """Time constant of the Ornstein-Uhlenbeck process, s."""

    def __post_init__(self) -> None:
        if self.scale < 0 or not math.isfinite(self.scale):
            raise ValueError(f"action noise scale must be a finite number >= 0, got {self.scale}")

    def sigmas(self) -> np.ndarray:
        """(17,) stationary standard deviations at scale 1, in ``ACTION_NAMES`` order (grippers 0)."""
        sigma = np.zeros(len(ACTION_NAMES))
        sigma[ACTION_NAMES.index("base_v")] = self.base_v
        sigma[ACTION_NAMES.index("base_omega")] = self.base_omega
        sigma[ACTION_NAMES.index("lift")] = self.lift
        sigma[[i for i, name in enumerate(ACTION_NAMES) if "_arm_j" in name]] = self.arm_joint
        return sigma


class ActionNoise:
    """One episode's noise: ``sample()`` gives the (17,) offset of the next control step."""

    def __init__(self, config: ActionNoiseConfig, seed: int, control_dt: float) -> None:
        self._rng = np.random.default_rng([seed, 0xDA27])
        self.episode_scale = float(config.scale * self._rng.uniform(0.0, 1.0))
        """This episode's multiplier of the configured standard deviations (recorded with it)."""
        self._sigma = config.sigmas() * self.episode_scale
        self._decay = math.exp(-control_dt / config.correlation_time)
        self._value = self._rng.standard_normal(len(ACTION_NAMES)) * self._sigma

    def sample(self) -> np.ndarray:
        """(17,) offset for this step (stationary std ``sigma * episode_scale``)."""
        innovation = self._rng.standard_normal(len(ACTION_NAMES)) * self._sigma
        self._value = self._decay * self._value + math.sqrt(1.0 - self._decay**2) * innovation
        return self._value.copy()
