"""Typed configuration of the simulated world; defaults are the paper's values (preset ``paper``).

Presets live in ``configs/sim/<name>.yaml`` (``paper`` = the empty overlay, ``wide``, ``none``,
``closer``, ``varied``, ``real``). Ranges are ``(low, high)`` pairs drawn uniformly from the scene
seed when their switch is on.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Any, Literal

from doorpass.errors import ConfigError
from doorpass.sim.door_geometry import HINGE_SIDES, DoorGeometry, HingeSide, check_geometry

Range = tuple[float, float]
ColorRange = tuple[Range, Range, Range]
"""(hue, saturation, value) ranges, each within 0 .. 1."""

SCENARIOS: tuple[str, ...] = ("nominal", "disturbance", "unseen_colors")
Scenario = Literal["nominal", "disturbance", "unseen_colors"]


@dataclass
class ControlConfig:
    control_hz: float = 10.0
    """Policy / expert control rate, Hz (the paper's 10 Hz)."""
    physics_dt: float = 0.002
    """Physics substep, s; one control period is ``1 / control_hz / physics_dt`` substeps."""


@dataclass
class ImageConfig:
    height: int = 180
    width: int = 240
    video_height: int = 360
    """Third-person video frame size (not an observation), pixels."""
    video_width: int = 480


@dataclass
class StartPoseConfig:
    """Where the base starts, relative to the doorway: x toward the wall, y along it."""

    lateral: float = 0.90
    """Distance from the wall's robot-side face to the base centre, m (the paper's 0.90)."""
    lateral_jitter: float = 0.03
    """Half width of the uniform draw around ``lateral``, m."""
    longitudinal: float = 0.0
    """Base centre's offset along the wall from the doorway centre, m (+ toward the hinge; a
    right-hinged door's start pose is the mirror image of a left-hinged one's)."""
    longitudinal_jitter: float = 0.03
    yaw_jitter: float = 1.00
    """Half width of the yaw draw around facing the door, rad (the paper prints +-1.00 rad)."""
    lift: float = 0.25
    """Lift height at the start, m."""


@dataclass
class DoorConfig:
    """Nominal door physics (sources in docs/simulation.md); the randomization draws around these."""

    mass: float = 25.0
    """Leaf mass, kg."""
    hinge_stiffness: float = 8.0
    """Closing spring, N·m/rad."""
    hinge_springref: float = -0.15
    """Spring rest angle, rad; below the shut angle 0 so the spring pre-loads the door shut."""
    hinge_damping: float = 6.0
    """Hinge viscous damping (the closer's hydraulics), N·m·s/rad."""
    hinge_frictionloss: float = 0.5
    """Hinge dry friction, N·m."""
    hinge_range: float = 1.75
    """Largest opening, rad."""
    latch_speed: float = 0.15
    """Closing speed the closer's latch valve holds the door to below ``closing_zone``, rad/s."""
    closing_zone: float = 0.3
    """Door angle below which the latch valve acts, rad."""
    handle_stiffness: float = 1.2
    """Lever return spring, N·m/rad."""
    handle_springref: float = 0.3
    """Lever spring rest angle, rad (above the rest stop 0: pre-loaded up)."""
    handle_damping: float = 0.02
    handle_range: Range = (-1.0, 0.0)
    unlatch_angle: float = 0.5
    """Lever press (rad, magnitude) beyond which the latch releases."""
    relatch_angle: float = 0.002
    """Door angle (rad) below which the latch engages again once the lever is up."""
    handle_turned_angle: float = 0.3
    """Lever press (rad, magnitude) counted as 'handle turned' in stage progress."""


@dataclass
class CloserConfig:
    """The door's closer (docs/simulation.md).

    ``spring_hinge`` is the paper's door: the hinge spring and latch valve of :class:`DoorConfig`.
    ``en1154`` fits each scene's door with an overhead closer of an EN 1154 power size
    (:mod:`doorpass.sim.closer`), drawn from the scene seed; the hinge then has no spring and its
    damping is the closer's, so the scene's ``hinge_stiffness`` and ``hinge_damping`` are 0.
    """

    kind: Literal["spring_hinge", "en1154"] = "spring_hinge"
    sizes: tuple[int, int] = (2, 4)
    """EN 1154 power sizes drawn, inclusive."""
    efficiency_max: float = 0.8
    """Efficiency is drawn between the size's least and this."""
    strength: Range = (0.0, 1.0)
    """Closing moment at 4 degrees: 0 = the size's least, 1 = the most its opening-moment limit allows."""
    moment_90_fraction: Range = (0.4, 0.6)
    """Closing moment at 92 degrees over that at 4 degrees (never under the size's least)."""
    sweep_speed: Range = (0.25, 0.4)
    """Closing speed the sweep valve allows at the latch-zone boundary, rad/s."""
    latch_speed: Range = (0.1, 0.2)
    """Closing speed the latch valve allows in the middle of the latch zone, rad/s."""
    latch_zone: float = 0.26
    """Angle below which the latch valve acts, rad (15 degrees)."""
    opening_damping: float = 1.0
    """Opening damping through the check valve, N·m·s/rad."""
    back_check_angle: float | None = 1.31
    """Angle past which opening is damped by the back-check, rad (75 degrees); None: none."""
    back_check_damping: float = 40.0
    """N·m·s/rad."""

    def __post_init__(self) -> None:
        from doorpass.sim.closer import EN1154_POWER_SIZES  # the table lives beside the model

        _check_range("closer.sizes", self.sizes)
        low, high = self.sizes
        if low not in EN1154_POWER_SIZES or high not in EN1154_POWER_SIZES:
            known = f"{min(EN1154_POWER_SIZES)} .. {max(EN1154_POWER_SIZES)}"
            raise ConfigError(f"config key 'closer.sizes': EN 1154 defines power sizes {known}, got {list(self.sizes)}")
        weakest = max(EN1154_POWER_SIZES[size].efficiency for size in range(low, high + 1))
        if not weakest <= self.efficiency_max < 1.0:
            raise ConfigError(
                f"config key 'closer.efficiency_max': {self.efficiency_max:g} must be at least {weakest:g} "
                f"(the least efficiency EN 1154 allows sizes {low} .. {high}) and below 1"
            )
        for name in ("strength", "moment_90_fraction"):
            lo, hi = getattr(self, name)
            if lo < 0.0 or hi > 1.0:
                raise ConfigError(f"config key 'closer.{name}': must lie within 0 .. 1, got {[lo, hi]}")
        for name, values in (
            ("sweep_speed", self.sweep_speed), ("latch_speed", self.latch_speed), ("latch_zone", (self.latch_zone,))
        ):  # fmt: skip
            if min(values) <= 0.0:
                raise ConfigError(f"config key 'closer.{name}': must be positive, got {getattr(self, name)}")


@dataclass
class SensorConfig:
    """Sensor and timing imperfections, for transfer to a real robot (docs/simulation.md).

    Off (``enabled: false``) in every preset so far; on, each episode draws its odometry errors,
    camera exposures and blurs from the scene seed, and each control step its noise from a
    generator seeded by the scene seed. A magnitude of 0 turns that one imperfection off.
    """

    enabled: bool = False
    odometry_scale_error: float = 0.01
    """Half width of the per-episode scale error of the odometry's distance, fraction."""
    odometry_yaw_drift: float = 0.002
    """Half width of the per-episode heading drift of the odometry, rad/s."""
    odometry_noise: float = 0.002
    """Standard deviation of the odometry's position reading, m (its heading: this, in rad)."""
    velocity_noise: float = 0.01
    """Standard deviation of the measured base speed (m/s) and turning rate (rad/s)."""
    joint_noise: float = 0.0005
    """Standard deviation of the encoders of the arm joints (rad) and the lift (m)."""
    gripper_noise: float = 0.01
    """Standard deviation of the finger closure reading, fraction of the travel."""
    exposure: Range = (0.75, 1.25)
    """Per-episode, per-camera gain on the image's brightness."""
    pixel_noise: float = 3.0
    """Standard deviation of each pixel's noise per frame, in 0 .. 255 units."""
    blur: Range = (0.0, 1.0)
    """Per-episode, per-camera Gaussian blur, its standard deviation in pixels (0: sharp)."""
    action_delay: int = 1
    """Control periods between a command and its execution."""
    timestamp_jitter: float = 0.005
    """Standard deviation of an observation's timestamp around the simulation time, s (clipped
    to a quarter of the control period, so timestamps keep their order)."""

    def __post_init__(self) -> None:
        for name in (
            "odometry_scale_error", "odometry_yaw_drift", "odometry_noise", "velocity_noise", "joint_noise",
            "gripper_noise", "pixel_noise", "timestamp_jitter", "action_delay",
        ):  # fmt: skip
            if getattr(self, name) < 0:
                raise ConfigError(f"config key 'sensors.{name}': must not be negative, got {getattr(self, name)}")
        _check_range("sensors.exposure", self.exposure)
        _check_range("sensors.blur", self.blur)
        if self.exposure[0] <= 0.0 or self.blur[0] < 0.0:
            raise ConfigError(
                f"config key 'sensors': exposure must be positive and blur not negative, got {list(self.exposure)}, "
                f"{list(self.blur)}"
            )


@dataclass
class LightingRandomization:
    enabled: bool = True
    count: tuple[int, int] = (1, 3)
    """Number of directional lights, inclusive range (the model holds 3)."""
    elevation: Range = (0.5, 1.4)
    """Light direction's angle below the horizon, rad."""
    azimuth: Range = (-3.14159, 3.14159)
    """Light direction's heading, rad."""
    intensity: Range = (0.3, 0.8)
    """Diffuse intensity of each light, 0 .. 1."""
    color_saturation: Range = (0.0, 0.3)
    """Tint of each light (hue uniform), 0 = white."""
    ambient: Range = (0.15, 0.4)


@dataclass
class AppearanceRandomization:
    enabled: bool = True
    door: ColorRange = ((0.0, 0.6), (0.1, 0.6), (0.3, 0.9))
    """Leaf colour (hue, saturation, value) ranges used in training."""
    handle: ColorRange = ((0.0, 1.0), (0.0, 0.3), (0.3, 0.95))
    frame: ColorRange = ((0.0, 1.0), (0.0, 0.4), (0.2, 0.8))
    wall: ColorRange = ((0.0, 1.0), (0.0, 0.25), (0.55, 0.95))
    floor: ColorRange = ((0.0, 1.0), (0.0, 0.3), (0.2, 0.7))
    unseen_door: ColorRange = ((0.7, 0.95), (0.7, 1.0), (0.5, 1.0))
    """Leaf colours of the ``unseen_colors`` scenario: hues and saturations outside ``door``."""
    unseen_handle: ColorRange = ((0.25, 0.45), (0.7, 1.0), (0.5, 1.0))


@dataclass
class DoorPhysicsRandomization:
    enabled: bool = True
    mass: Range = (20.0, 30.0)
    hinge_damping: Range = (4.5, 7.5)
    hinge_stiffness: Range = (6.5, 9.5)
    hinge_frictionloss: Range = (0.3, 0.7)


@dataclass
class GeometryRandomization:
    """The door's shape drawn per scene (:mod:`doorpass.sim.door_geometry`); off: ``geometry``."""

    enabled: bool = False
    leaf_width: Range = (0.80, 1.00)
    """m."""
    handle_height: Range = (0.95, 1.10)
    """Lever pivot height, m."""
    lever_length: Range = (0.11, 0.15)
    """m."""
    frame_depth: Range = (0.10, 0.20)
    """Wall and frame depth, m."""
    hinge_sides: tuple[HingeSide, ...] = HINGE_SIDES
    """Hinge sides drawn from, equally likely."""

    def __post_init__(self) -> None:
        for name in ("leaf_width", "handle_height", "lever_length", "frame_depth"):
            _check_range(f"randomization.geometry.{name}", getattr(self, name))
        check_geometry("randomization.geometry", self.leaf_width, self.handle_height, self.lever_length, self.frame_depth)
        if not self.hinge_sides:
            raise ConfigError(f"config key 'randomization.geometry.hinge_sides': name at least one of {list(HINGE_SIDES)}")


@dataclass
class RandomizationConfig:
    start_pose: bool = True
    """Draw the start pose within the jitters of ``StartPoseConfig``; off: the nominal pose."""
    lighting: LightingRandomization = field(default_factory=LightingRandomization)
    appearance: AppearanceRandomization = field(default_factory=AppearanceRandomization)
    door_physics: DoorPhysicsRandomization = field(default_factory=DoorPhysicsRandomization)
    geometry: GeometryRandomization = field(default_factory=GeometryRandomization)


@dataclass
class DisturbanceConfig:
    """The ``disturbance`` scenario: a push that shuts the door partway through opening."""

    time: Range = (6.0, 14.0)
    """Earliest push time after the episode start, s; the push waits until the door is open."""
    min_door_angle: float = 0.3
    """The push starts only once the door is open this far, rad."""
    force: Range = (40.0, 80.0)
    """Push force at the leaf's free edge, normal to the leaf, toward shut, N."""
    duration: float = 1.5
    """Length of the push, s."""


@dataclass
class EpisodeConfig:
    time_limit: float = 60.0
    """Episode length limit, s."""
    breaking_force: float = 600.0
    """Contact normal force between the robot and the wall, frame or leaf that counts as a breaking
    collision, N (grasp contacts of the fingers on the handle excluded)."""
    pass_margin: float = 0.05
    """The base counts as through when its whole footprint is this far beyond the wall's far face, m."""


@dataclass
class ActionLimits:
    """Limits that actions are clamped to (documented in docs/robot-interface.md)."""

    base_v: Range = (-0.5, 0.5)
    """Forward speed, m/s."""
    base_omega: Range = (-1.0, 1.0)
    """Turning rate, rad/s."""


@dataclass
class SimConfig:
    control: ControlConfig = field(default_factory=ControlConfig)
    images: ImageConfig = field(default_factory=ImageConfig)
    start: StartPoseConfig = field(default_factory=StartPoseConfig)
    door: DoorConfig = field(default_factory=DoorConfig)
    geometry: DoorGeometry = field(default_factory=DoorGeometry)
    """The door's shape when ``randomization.geometry`` is off (the paper's door)."""
    closer: CloserConfig = field(default_factory=CloserConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    actions: ActionLimits = field(default_factory=ActionLimits)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    shadows: bool = False
    """One shadow-casting light (slower rendering); off by default."""


def load_sim_config(preset: str = "paper", overrides: tuple[str, ...] | list[str] = ()) -> SimConfig:
    """The :class:`SimConfig` of preset ``configs/sim/<preset>.yaml`` with ``key.sub=value`` overrides."""
    from doorpass.config import load_preset

    config = load_preset(SimConfig, "sim", preset, overrides)
    check_ranges(config)
    return config


def check_ranges(config: Any, where: str = "") -> None:
    """Raise :class:`ConfigError` naming the key of any ``(low, high)`` range whose low end exceeds
    its high end, anywhere in the dataclass ``config``."""
    hints = typing.get_type_hints(type(config))
    for item in dataclasses.fields(config):
        value, key = getattr(config, item.name), f"{where}{item.name}"
        if dataclasses.is_dataclass(value):
            check_ranges(value, f"{key}.")
        elif hints[item.name] in (Range, tuple[int, int]):
            _check_range(key, value)
        elif hints[item.name] == ColorRange:
            for channel, pair in zip(("hue", "saturation", "value"), value):
                _check_range(f"{key} ({channel})", pair)


def _check_range(key: str, pair: tuple[float, float]) -> None:
    low, high = pair
    if low > high:
        raise ConfigError(f"config key '{key}': the low end {low:g} exceeds the high end {high:g}")
