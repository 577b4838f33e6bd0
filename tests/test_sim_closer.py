"""The EN 1154 closer on the physics alone: a test rig turns the door in real MuJoCo, no robot.

The rig drives the hinge at a slow constant speed, as the standard's test rig does, and reads the
moment it takes (opening) or the moment the door gives (closing). The hydraulic damping adds a
term proportional to the speed, so each moment is measured at two speeds and extrapolated to
zero; the door's own hinge friction is set to 0, as on the standard's rig.
"""

from __future__ import annotations

import dataclasses
import math
import re

import mujoco
import numpy as np
import pytest

from doorpass.errors import ConfigError
from doorpass.sim import DoorWorld, draw_scene, load_sim_config, names
from doorpass.sim.closer import EN1154_POWER_SIZES, draw_closer

RIG_SPEED = 0.05
"""rad/s; the rig measures at this speed and twice it."""
RIG_STIFFNESS = 400000.0
"""The rig's position gain, N·m/rad: it lags its target by under 0.0005 rad at the largest moment."""
RIG_DAMPING = 3000.0
"""N·m·s/rad."""
RIG_LEAD_IN = 0.02
"""The rig starts this far before the angle it reads, rad: its start-up has settled by then."""
RIG_WINDOW = 0.005
"""Half width of the window the rig averages over, rad."""
RIG_TOLERANCE = 0.001
"""Relative error the rig's extrapolation may leave (its speed-squared and settling terms)."""
EXTREMES = {"weakest": (0.0, 0.0), "strongest": (1.0, 1.0)}
"""(strength, fraction of the efficiency's range) of the two closers drawn per size."""


@pytest.fixture(scope="module")
def world():
    world = DoorWorld(load_sim_config("none"))
    yield world
    world.close()


def _closer_config(sizes: tuple[int, int], extreme: str):
    strength, efficiency = EXTREMES[extreme]
    size_min = EN1154_POWER_SIZES[sizes[0]].efficiency
    overrides = [
        "closer.kind=en1154", f"closer.sizes=[{sizes[0]}, {sizes[1]}]", f"closer.strength=[{strength}, {strength}]",
        f"closer.efficiency_max={size_min + efficiency * (0.8 - size_min) + 1e-9}",
    ]  # fmt: skip
    return load_sim_config("none", overrides)


def _reset(world: DoorWorld, config, seed: int, door_angle: float, hinge_friction: float = 0.0):
    """The door of ``config``'s scene ``seed`` at ``door_angle``, unlatched, the robot 3 m back."""
    scene = dataclasses.replace(draw_scene(config, seed), start_x=-3.0, hinge_frictionloss=hinge_friction)
    world.reset(scene)
    m, d = world.model, world.data
    d.eq_active[m.equality(names.LATCH_EQUALITY).id] = 0
    d.qpos[world.door.hinge_qpos] = door_angle
    mujoco.mj_forward(m, d)
    world.apply_action(world.hold_action())
    return scene


def _rig_moment(world: DoorWorld, config, angle: float, opening: bool, speed: float) -> float:
    """The rig's moment (N·m, positive opens) while it turns the door through ``angle`` at ``speed``,
    averaged over a window centred on ``angle``."""
    direction = 1.0 if opening else -1.0
    start = angle - direction * RIG_LEAD_IN
    _reset(world, config, 0, start)
    m, d = world.model, world.data
    leaf, dof = m.body(names.DOOR_BODY).id, world.door.hinge_dof
    d.qvel[dof] = direction * speed
    axis = np.array([0.0, 0.0, -1.0])  # the hinge axis: a positive moment about it opens
    moments = []
    for step in range(int(round((RIG_LEAD_IN + RIG_WINDOW) / speed / m.opt.timestep))):
        target = start + direction * speed * (step + 1) * m.opt.timestep
        moment = RIG_STIFFNESS * (target - d.qpos[world.door.hinge_qpos]) + RIG_DAMPING * (direction * speed - d.qvel[dof])
        world.door.apply_forces(d, None, world.stats)
        d.xfrc_applied[leaf, 3:] = moment * axis
        mujoco.mj_step(m, d)
        if abs(target - angle) <= RIG_WINDOW:
            moments.append(moment)
    return float(np.mean(moments))


def _quasi_static(world: DoorWorld, config, angle: float, opening: bool) -> float:
    """The rig's moment extrapolated to zero speed, N·m: opening, what the user pays; closing, what
    the closer gives (the rig holds the door back with it)."""
    slow = _rig_moment(world, config, angle, opening, RIG_SPEED)
    fast = _rig_moment(world, config, angle, opening, 2 * RIG_SPEED)
    return 2 * slow - fast


@pytest.mark.parametrize("size", sorted(EN1154_POWER_SIZES))
@pytest.mark.parametrize("extreme", sorted(EXTREMES))
def test_each_size_meets_the_standards_moments_and_efficiency(world, size, extreme):
    config = _closer_config((size, size), extreme)
    limits = EN1154_POWER_SIZES[size]
    closer = draw_scene(config, 0).closer
    assert closer is not None and closer.size == size
    low = 1.0 - RIG_TOLERANCE
    shut = [_quasi_static(world, config, math.radians(a), opening=False) for a in (0.5, 4.0)]
    wide = [_quasi_static(world, config, math.radians(a), opening=False) for a in (88.0, 92.0)]
    opening = {a: _quasi_static(world, config, math.radians(a), opening=True) for a in (1.5, 4.0, 30.0, 60.0)}
    # The door cannot be turned open through 0 degrees from below: the rig's reading at 0 is the
    # line through its readings at 1.5 and 4 degrees (the closer's spring moment is linear).
    opening[0.0] = opening[1.5] - (opening[4.0] - opening[1.5]) * 1.5 / 2.5
    assert min(shut) >= limits.closing_moment_shut * low, shut
    assert min(wide) >= limits.closing_moment_90 * low, wide
    assert max(opening.values()) <= limits.opening_moment_max / low, opening
    assert shut[1] / opening[4.0] >= limits.efficiency * low, (shut, opening)
    # the rig reads the model's own figures: the physics is the closer of docs/simulation.md
    assert shut[1] == pytest.approx(closer.closing_moment(math.radians(4.0)), rel=RIG_TOLERANCE)
    assert opening[60.0] == pytest.approx(closer.opening_moment(math.radians(60.0)), rel=RIG_TOLERANCE)
    if extreme == "weakest":  # the draw reaches the standard's least, not more
        assert shut[1] == pytest.approx(limits.closing_moment_shut, rel=RIG_TOLERANCE)
    else:  # ... and its opening limit
        assert opening[0.0] == pytest.approx(limits.opening_moment_max, rel=RIG_TOLERANCE)


def _release(world: DoorWorld, config, seed: int, door_angle: float, seconds: float = 20.0):
    """Let the door of scene ``seed`` go at rest at ``door_angle``; (latch time s or None, angles
    after each control step rad)."""
    scene = _reset(world, config, seed, door_angle, hinge_friction=draw_scene(config, seed).hinge_frictionloss)
    assert scene.closer is not None
    latched_at, angles = None, []
    for step in range(int(round(seconds / world.control_dt))):
        world.step()
        angles.append(world.door_angle())
        if latched_at is None and world.latched():
            latched_at = (step + 1) * world.control_dt
    return latched_at, np.array(angles)


CLOSER_SEEDS = range(6)
"""Scenes of the ``closer`` preset: sizes 2-4, 20-60 kg, every closer parameter drawn."""


@pytest.mark.parametrize("seed", CLOSER_SEEDS)
def test_closer_doors_latch_from_every_start_angle_without_bouncing(world, seed):
    config = load_sim_config("closer")
    for degrees in (5, 30, 60, 90):
        latched_at, angles = _release(world, config, seed, math.radians(degrees), seconds=14.0)
        assert latched_at is not None, (seed, degrees)
        after = angles[int(round(latched_at / world.control_dt)) :]
        assert after.max() < 0.003, (seed, degrees)  # latched and stays shut: no bounce


@pytest.mark.parametrize("seed", CLOSER_SEEDS)
def test_closing_time_from_90_degrees_lies_in_the_documented_range(world, seed):
    """docs/simulation.md: a ``closer`` door let go at 90 degrees latches after 5 to 11 s."""
    latched_at, _ = _release(world, load_sim_config("closer"), seed, math.radians(90), seconds=14.0)
    assert latched_at is not None and 5.0 <= latched_at <= 11.0, latched_at


def test_the_spring_hinge_door_draws_no_closer_and_reads_as_before():
    scene = draw_scene(load_sim_config("paper"), 3)
    assert scene.closer is None and "closer" not in scene.to_json()
    closer_scene = draw_scene(load_sim_config("closer"), 3)
    assert closer_scene.to_json()["closer"]["size"] in (2, 3, 4)
    assert closer_scene.hinge_stiffness == closer_scene.hinge_damping == 0.0
    assert closer_scene.start_x == scene.start_x and closer_scene.door_rgb == scene.door_rgb  # same stream


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["closer.sizes=[0, 3]"], "'closer.sizes': EN 1154 defines power sizes 1 .. 7"),
        (["closer.sizes=[3, 8]"], "'closer.sizes': EN 1154 defines power sizes 1 .. 7"),
        (["closer.sizes=[4, 2]"], "'closer.sizes': the low end 4 exceeds the high end 2"),
        (["closer.sizes=[4, 6]", "closer.efficiency_max=0.6"], "'closer.efficiency_max': 0.6 must be at least 0.65"),
        (["closer.strength=[0.5, 1.5]"], "'closer.strength': must lie within 0 .. 1"),
        (["closer.latch_speed=[0.0, 0.2]"], "'closer.latch_speed': must be positive"),
        (["randomization.door_physics.mass=[60, 20]"], "'randomization.door_physics.mass': the low end 60"),
        (["randomization.appearance.door=[[0.5, 0.1], [0, 1], [0, 1]]"], "'randomization.appearance.door (hue)'"),
    ],
)
def test_bad_closer_and_range_settings_name_the_key(overrides, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_sim_config("closer", overrides)


def test_draws_stay_inside_the_standard_for_every_size_and_seed():
    """Beyond the rig's two extremes: many draws, checked on the model's own moment figures."""
    rng = np.random.default_rng(5)
    for size, limits in EN1154_POWER_SIZES.items():
        config = load_sim_config("none", ["closer.kind=en1154", f"closer.sizes=[{size}, {size}]"]).closer
        for _ in range(200):
            closer = draw_closer(rng, config)
            shut = min(closer.closing_moment(math.radians(a)) for a in (0.0, 4.0))
            assert shut >= limits.closing_moment_shut - 1e-9
            assert closer.closing_moment(math.radians(92.0)) >= limits.closing_moment_90 - 1e-9
            assert closer.opening_moment(0.0) <= limits.opening_moment_max + 1e-9
            angle = math.radians(4.0)
            assert closer.closing_moment(angle) / closer.opening_moment(angle) >= limits.efficiency - 1e-9
