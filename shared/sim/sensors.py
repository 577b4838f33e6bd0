"""What the robot's sensors make of the world: odometry drift and noise, encoder noise, camera
exposure, noise and blur, delayed commands and jittered timestamps (``SensorConfig``).

Each episode's own errors (odometry scale and heading drift, each camera's exposure and blur) are
drawn with the scene (:func:`draw_sensor_errors`, from the scene's stream). The noise of each
control step comes from a generator seeded by the scene seed and the step, so a reading is the
same however often it is asked for and whichever process asks.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from doorpass.layout import ARMS, CAMERAS, STATE_NAMES, index
from doorpass.sim import names
from doorpass.sim.config import SensorConfig

NOISE_STREAM = 0x5E115
"""Second word of the per-step noise generators' seed (``[scene seed, NOISE_STREAM, step, ...]``)."""


@dataclass(frozen=True)
class SensorErrors:
    """One episode's sensor errors."""

    odometry_scale: float
    """Odometry distance over true distance."""
    odometry_yaw_drift: float
    """Heading drift of the odometry, rad/s."""
    exposure: tuple[float, ...]
    """Brightness gain per camera, in ``CAMERAS`` order."""
    blur: tuple[float, ...]
    """Gaussian blur per camera, standard deviation in pixels, in ``CAMERAS`` order."""


def draw_sensor_errors(rng: np.random.Generator, config: SensorConfig) -> SensorErrors:
    """One episode's errors under ``config`` (drawn in this order)."""
    return SensorErrors(
        odometry_scale=1.0 + float(rng.uniform(-config.odometry_scale_error, config.odometry_scale_error)),
        odometry_yaw_drift=float(rng.uniform(-config.odometry_yaw_drift, config.odometry_yaw_drift)),
        exposure=tuple(float(rng.uniform(*config.exposure)) for _ in CAMERAS),
        blur=tuple(float(rng.uniform(*config.blur)) for _ in CAMERAS),
    )


class Sensors:
    """The sensors of one world; ``reset`` per episode, ``advance`` after each control step."""

    def __init__(self, config: SensorConfig, control_dt: float) -> None:
        self.config = config
        self.control_dt = control_dt
        self.errors: SensorErrors | None = None
        self._seed = 0
        self._step = 0
        self._odometry = np.zeros(3)
        """Odometry's pose (x m, y m, yaw rad) in the start frame, integrated with its errors."""
        self._true = np.zeros(3)
        """The true pose in the start frame at the last step, for the increments."""
        self._commands: deque[np.ndarray] = deque()
        self._step_noise = np.zeros(len(STATE_NAMES))
        self._stamp_offset = 0.0

    @property
    def active(self) -> bool:
        """Sensors on for this episode (it has drawn errors)."""
        return self.errors is not None

    def reset(self, seed: int, errors: SensorErrors | None, hold: np.ndarray) -> None:
        """A new episode of scene ``seed`` (``errors`` None: perfect sensors); ``hold`` (17,) is the
        command executed while the first commands are still on their way."""
        self.errors = errors
        self._seed = seed
        self._step = 0
        self._odometry[:] = 0.0
        self._true[:] = 0.0
        self._commands = deque([hold.copy()] * self.config.action_delay) if errors is not None else deque()
        self._draw_step_noise()

    def command(self, action: np.ndarray) -> np.ndarray:
        """The command (17,) to execute now, given the one (17,) just issued: ``action_delay``
        periods old with sensors on, else ``action`` itself."""
        if not self._commands:
            return action
        self._commands.append(action.copy())
        return self._commands.popleft()

    def advance(self, true_pose: np.ndarray) -> None:
        """After a control step, with sensors on (:attr:`active`): integrate the odometry from the
        true pose (x, y, yaw) in the start frame, and draw the next step's noise."""
        self._step += 1
        delta = true_pose[:2] - self._true[:2]
        forward = np.array([math.cos(self._true[2]), math.sin(self._true[2])])
        sideways = np.array([-forward[1], forward[0]])
        along, across = delta @ forward, delta @ sideways  # the motion in the base's own frame
        yaw = self._odometry[2]
        heading = np.array([math.cos(yaw), math.sin(yaw)])
        normal = np.array([-heading[1], heading[0]])
        self._odometry[:2] += self.errors.odometry_scale * (along * heading + across * normal)
        turn = _wrap(true_pose[2] - self._true[2])
        self._odometry[2] = _wrap(yaw + turn + self.errors.odometry_yaw_drift * self.control_dt)
        self._true[:] = true_pose
        self._draw_step_noise()

    def read_state(self, state: np.ndarray) -> np.ndarray:
        """The measured state (20,) float32 from the true one (20,) float32 (odometry in the start frame)."""
        if self.errors is None:
            return state
        out = state.astype(np.float64)
        out[_ODOMETRY] = self._odometry
        out += self._step_noise
        out[_ODOMETRY[2]] = _wrap(out[_ODOMETRY[2]])
        return out.astype(np.float32)

    def read_image(self, camera: str, image: np.ndarray) -> np.ndarray:
        """The camera's image (H, W, 3) uint8 from the rendered one: exposure, blur, then noise."""
        if self.errors is None:
            return image
        k = CAMERAS.index(camera)
        out = image.astype(np.float32) * self.errors.exposure[k]
        out = _gaussian_blur(out, self.errors.blur[k])
        if self.config.pixel_noise > 0:
            rng = np.random.default_rng([self._seed, NOISE_STREAM, self._step, 1 + k])
            out += rng.normal(0.0, self.config.pixel_noise, out.shape).astype(np.float32)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)

    def stamp(self, time: float) -> float:
        """The timestamp (s) the robot gives an observation taken at simulation ``time``."""
        return time + self._stamp_offset

    def _draw_step_noise(self) -> None:
        c = self.config
        if self.errors is None:
            return
        rng = np.random.default_rng([self._seed, NOISE_STREAM, self._step, 0])
        scale = np.zeros(len(STATE_NAMES))
        scale[_ODOMETRY] = c.odometry_noise
        scale[_VELOCITIES] = c.velocity_noise
        scale[_JOINTS] = c.joint_noise
        scale[_GRIPPERS] = c.gripper_noise
        self._step_noise = rng.normal(0.0, 1.0, len(STATE_NAMES)) * scale
        bound = self.control_dt / 4
        self._stamp_offset = float(np.clip(rng.normal(0.0, c.timestamp_jitter), -bound, bound))


def _gaussian_blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """(H, W, C) float32 blurred by a separable Gaussian of ``sigma`` pixels (edges repeated)."""
    if sigma < 0.1:
        return image
    radius = max(1, int(math.ceil(3 * sigma)))
    taps = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    taps = (taps / taps.sum()).astype(np.float32)
    for axis in (0, 1):
        padded = np.pad(image, [(radius, radius) if a == axis else (0, 0) for a in range(3)], mode="edge")
        length = image.shape[axis]
        image = sum(
            w * np.take(padded, np.arange(i, i + length), axis=axis) for i, w in enumerate(taps)
        )  # type: ignore[assignment]
    return image


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


_ODOMETRY = np.array([index(STATE_NAMES, n) for n in ("odom_x", "odom_y", "odom_yaw")])
_VELOCITIES = np.array([index(STATE_NAMES, n) for n in ("base_v", "base_omega")])
_JOINTS = np.array([index(STATE_NAMES, "lift")] + [index(STATE_NAMES, n) for a in ARMS for n in names.arm_joints(a)])
_GRIPPERS = np.array([index(STATE_NAMES, f"{a}_gripper") for a in ARMS])
