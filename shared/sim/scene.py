"""One episode's scene: everything randomized, drawn from the scene seed alone.

``draw_scene(config, seed, scenario)`` is the only place that draws; the world applies a
:class:`Scene` without drawing anything, so the same seed gives the same scene on any machine
(numpy's PCG64 stream of ``SeedSequence(seed)``; draws happen in a fixed order).
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from doorpass.config import config_to_dict
from doorpass.sim.closer import Closer, draw_closer
from doorpass.sim.config import SCENARIOS, ColorRange, GeometryRandomization, LightingRandomization, Range, SimConfig
from doorpass.sim.door_geometry import PAPER_DOOR, DoorGeometry
from doorpass.sim.sensors import SensorErrors, draw_sensor_errors

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Light:
    direction: tuple[float, float, float]
    """Unit vector the light shines along (world frame)."""
    diffuse: RGB


@dataclass(frozen=True)
class Push:
    """A push that shuts the door: starts at ``time`` once the door is open ``min_door_angle``."""

    time: float
    """Earliest start after the episode start, s."""
    force: float
    """N, at the leaf's free edge, normal to the leaf, toward shut."""
    duration: float
    """s."""
    min_door_angle: float
    """rad."""


@dataclass(frozen=True)
class Scene:
    seed: int
    scenario: str
    start_x: float
    """Base centre, world x, m (the wall's robot-side face is x = 0)."""
    start_y: float
    """Base centre, world y, m (the doorway centre is y = 0)."""
    start_yaw: float
    """rad, 0 = facing the door (world +x)."""
    start_lift: float
    """m."""
    door_mass: float
    """kg."""
    hinge_damping: float
    """N·m·s/rad (0 with a closer: its valves damp the hinge)."""
    hinge_stiffness: float
    """N·m/rad (0 with a closer: no hinge spring)."""
    hinge_frictionloss: float
    """N·m."""
    door_rgb: RGB
    handle_rgb: RGB
    frame_rgb: RGB
    wall_rgb: RGB
    floor_rgb: RGB
    lights: tuple[Light, ...]
    """The lights switched on, in model order (``names.LIGHTS``)."""
    ambient: float
    """Headlight ambient intensity, 0 .. 1."""
    push: Push | None
    """The ``disturbance`` scenario's push; None in the other scenarios."""
    closer: Closer | None
    """The door's EN 1154 closer; None for the spring hinge (``closer.kind``)."""
    sensors: SensorErrors | None
    """This episode's sensor errors; None with perfect sensors (``sensors.enabled``)."""
    geometry: DoorGeometry
    """The door's shape: drawn with ``randomization.geometry`` on, else the config's ``geometry``."""

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict (lists for tuples), as kept in ``EpisodeMeta.scene``; ``closer`` and
        ``sensors`` only where the scene has them and ``geometry`` only where it is not the paper's
        door, so the paper's scenes read as they always have."""
        data = config_to_dict(self)
        for extra in ("closer", "sensors"):
            if data[extra] is None:
                del data[extra]
        if self.geometry == PAPER_DOOR:
            del data["geometry"]
        return data


def draw_scene(config: SimConfig, seed: int, scenario: str = "nominal") -> Scene:
    """Draw the scene of ``seed`` under ``config`` for ``scenario`` (one of ``SCENARIOS``)."""
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario must be one of {SCENARIOS}, got {scenario!r}")
    if seed < 0:
        raise ValueError(f"seed must be non-negative, got {seed}")
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))
    rand = config.randomization
    start = config.start

    def jitter(half: float, on: bool) -> float:
        value = rng.uniform(-half, half)  # always drawn: switches do not shift later draws
        return float(value) if on else 0.0

    start_x = -(start.lateral + jitter(start.lateral_jitter, rand.start_pose))
    start_y = start.longitudinal + jitter(start.longitudinal_jitter, rand.start_pose)
    start_yaw = jitter(start.yaw_jitter, rand.start_pose)

    physics = rand.door_physics
    door = config.door

    def physical(draw_range: Range, nominal: float) -> float:
        value = rng.uniform(*draw_range)
        return float(value) if physics.enabled else nominal

    door_mass = physical(physics.mass, door.mass)
    hinge_damping = physical(physics.hinge_damping, door.hinge_damping)
    hinge_stiffness = physical(physics.hinge_stiffness, door.hinge_stiffness)
    hinge_frictionloss = physical(physics.hinge_frictionloss, door.hinge_frictionloss)

    look = rand.appearance
    unseen = scenario == "unseen_colors"

    def color(hsv: ColorRange, nominal: RGB) -> RGB:
        value = _hsv_color(rng, hsv)
        return value if look.enabled else nominal

    door_rgb = color(look.door, NOMINAL_COLORS["door"])
    handle_rgb = color(look.handle, NOMINAL_COLORS["handle"])
    frame_rgb = color(look.frame, NOMINAL_COLORS["frame"])
    wall_rgb = color(look.wall, NOMINAL_COLORS["wall"])
    floor_rgb = color(look.floor, NOMINAL_COLORS["floor"])
    unseen_door = _hsv_color(rng, look.unseen_door)
    unseen_handle = _hsv_color(rng, look.unseen_handle)
    if unseen:  # never seen in training, whatever the switches say
        door_rgb, handle_rgb = unseen_door, unseen_handle

    lighting = rand.lighting
    count = int(rng.integers(lighting.count[0], lighting.count[1] + 1))
    drawn = [_light(rng, lighting) for _ in range(3)]
    ambient = float(rng.uniform(*lighting.ambient))
    if lighting.enabled:
        lights = tuple(drawn[:count])
    else:
        lights = NOMINAL_LIGHTS
        ambient = NOMINAL_AMBIENT

    push_time = float(rng.uniform(*config.disturbance.time))
    push_force = float(rng.uniform(*config.disturbance.force))
    push = None
    if scenario == "disturbance":
        push = Push(push_time, push_force, config.disturbance.duration, config.disturbance.min_door_angle)

    # drawn last, each only where it is on, so the paper's scenes draw what they always drew
    closer = None
    if config.closer.kind == "en1154":
        closer = draw_closer(rng, config.closer)
        hinge_damping = hinge_stiffness = 0.0
    sensors = draw_sensor_errors(rng, config.sensors) if config.sensors.enabled else None
    shape = rand.geometry
    geometry = _draw_geometry(rng, shape) if shape.enabled else config.geometry
    # the start is drawn for a left-hinged door; a right-hinged door's is its mirror image
    start_y, start_yaw = geometry.side * start_y, geometry.side * start_yaw

    return Scene(
        seed=int(seed),
        scenario=scenario,
        start_x=start_x,
        start_y=start_y,
        start_yaw=start_yaw,
        start_lift=start.lift,
        door_mass=door_mass,
        hinge_damping=hinge_damping,
        hinge_stiffness=hinge_stiffness,
        hinge_frictionloss=hinge_frictionloss,
        door_rgb=door_rgb,
        handle_rgb=handle_rgb,
        frame_rgb=frame_rgb,
        wall_rgb=wall_rgb,
        floor_rgb=floor_rgb,
        lights=lights,
        ambient=ambient,
        push=push,
        closer=closer,
        sensors=sensors,
        geometry=geometry,
    )


NOMINAL_COLORS: dict[str, RGB] = {
    "door": (0.6, 0.42, 0.25),
    "handle": (0.75, 0.75, 0.78),
    "frame": (0.55, 0.5, 0.45),
    "wall": (0.85, 0.84, 0.8),
    "floor": (0.5, 0.5, 0.5),
}
"""Appearance with randomization off."""
NOMINAL_LIGHTS: tuple[Light, ...] = (
    Light((0.3, 0.2, -0.93), (0.6, 0.6, 0.6)),
    Light((-0.4, -0.3, -0.87), (0.3, 0.3, 0.3)),
)
NOMINAL_AMBIENT = 0.25


def _hsv_color(rng: np.random.Generator, hsv: ColorRange) -> RGB:
    h, s, v = (float(rng.uniform(lo, hi)) for lo, hi in hsv)
    return tuple(round(c, 6) for c in colorsys.hsv_to_rgb(h % 1.0, s, v))  # type: ignore[return-value]


def _draw_geometry(rng: np.random.Generator, shape: GeometryRandomization) -> DoorGeometry:
    leaf_width, handle_height, lever_length, frame_depth = (
        float(rng.uniform(*getattr(shape, name))) for name in ("leaf_width", "handle_height", "lever_length", "frame_depth")
    )
    side = shape.hinge_sides[int(rng.integers(len(shape.hinge_sides)))]
    return DoorGeometry(leaf_width, handle_height, lever_length, frame_depth, side)


def _light(rng: np.random.Generator, lighting: LightingRandomization) -> Light:
    elevation = rng.uniform(*lighting.elevation)
    azimuth = rng.uniform(*lighting.azimuth)
    intensity = rng.uniform(*lighting.intensity)
    tint = colorsys.hsv_to_rgb(rng.uniform(0.0, 1.0), rng.uniform(*lighting.color_saturation), 1.0)
    direction = (
        math.cos(elevation) * math.cos(azimuth),
        math.cos(elevation) * math.sin(azimuth),
        -math.sin(elevation),
    )
    return Light(
        tuple(round(c, 6) for c in direction),  # type: ignore[arg-type]
        tuple(round(intensity * c, 6) for c in tint),  # type: ignore[arg-type]
    )
