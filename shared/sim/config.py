"""Typed configuration of the simulated world; defaults are the paper's values (preset ``paper``).

Presets live in ``configs/sim/<name>.yaml`` (``paper`` = the empty overlay, ``wide``, ``none``).
Ranges are ``(low, high)`` pairs drawn uniformly from the scene seed when their switch is on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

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
    """Base centre's offset along the wall from the doorway centre, m (+ toward the hinge)."""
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
class RandomizationConfig:
    start_pose: bool = True
    """Draw the start pose within the jitters of ``StartPoseConfig``; off: the nominal pose."""
    lighting: LightingRandomization = field(default_factory=LightingRandomization)
    appearance: AppearanceRandomization = field(default_factory=AppearanceRandomization)
    door_physics: DoorPhysicsRandomization = field(default_factory=DoorPhysicsRandomization)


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
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    actions: ActionLimits = field(default_factory=ActionLimits)
    shadows: bool = False
    """One shadow-casting light (slower rendering); off by default."""


def load_sim_config(preset: str = "paper", overrides: tuple[str, ...] | list[str] = ()) -> SimConfig:
    """The :class:`SimConfig` of preset ``configs/sim/<preset>.yaml`` with ``key.sub=value`` overrides."""
    from doorpass.config import load_preset

    return load_preset(SimConfig, "sim", preset, overrides)
