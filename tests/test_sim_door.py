"""Door physics: latch, handle, self-closing hinge (real MuJoCo, robot parked out of the way)."""

from __future__ import annotations

import dataclasses
import itertools
import math

import mujoco
import numpy as np
import pytest

from doorpass.sim import DoorWorld, draw_scene, load_sim_config, names


@pytest.fixture(scope="module")
def world():
    config = load_sim_config("none")
    world = DoorWorld(config)
    yield world
    world.close()


def _reset_parked(world: DoorWorld, door_angle: float = 0.0, latched: bool = True) -> None:
    """Nominal scene with the robot 3 m back from the wall, so only the door moves."""
    world.reset(dataclasses.replace(draw_scene(world.config, seed=0), start_x=-3.0))
    d = world.data
    d.qpos[world.model.jnt_qposadr[world.model.joint(names.DOOR_HINGE_JOINT).id]] = door_angle
    d.eq_active[world.model.equality(names.LATCH_EQUALITY).id] = int(latched)
    d.xfrc_applied[:] = 0.0
    mujoco.mj_forward(world.model, d)
    world.apply_action(world.hold_action())


def _pull_at_handle(world: DoorWorld, force: float) -> None:
    """A steady pull of ``force`` N toward the robot (-x) at the handle's grip point."""
    m, d = world.model, world.data
    leaf = m.body(names.DOOR_BODY).id
    point = d.site(names.HANDLE_GRIP_SITE).xpos
    f = np.array([-force, 0.0, 0.0])
    d.xfrc_applied[leaf, :3] = f
    d.xfrc_applied[leaf, 3:] = np.cross(point - d.xipos[leaf], f)


def _press_handle(world: DoorWorld, torque: float) -> None:
    """Torque of ``torque`` N·m about the lever's axis pressing it down (negative handle angle)."""
    m, d = world.model, world.data
    handle = m.body(names.HANDLE_BODY).id
    axis = d.xaxis[m.joint(names.HANDLE_JOINT).id]
    d.xfrc_applied[handle, 3:] = -torque * axis


def _run(world: DoorWorld, seconds: float) -> None:
    for _ in range(int(round(seconds / world.control_dt))):
        world.step()


def test_latched_door_holds_against_40_newton_pull(world):
    _reset_parked(world)
    _pull_at_handle(world, 40.0)
    _run(world, 2.0)
    assert world.latched()
    assert world.door_angle() < 0.01
    assert not world.progress.unlatched


def test_turned_handle_plus_pull_opens_the_door(world):
    _reset_parked(world)
    _press_handle(world, 2.0)
    _pull_at_handle(world, 40.0)
    _run(world, 1.5)  # the world-fixed torque stops pressing once the leaf has swung: fine here
    assert not world.latched()
    assert world.progress.handle_turned and world.progress.unlatched
    assert world.door_angle() > 0.3


def test_pull_without_turning_the_handle_does_not_open(world):
    _reset_parked(world)
    _press_handle(world, 0.2)  # too weak to reach the unlatch angle against the return spring
    _pull_at_handle(world, 40.0)
    _run(world, 1.5)
    assert world.latched()
    assert world.door_angle() < 0.01


def test_released_from_60_degrees_closes_and_latches_as_documented(world):
    """docs/simulation.md: the nominal door let go at 60° peaks at 0.71 rad/s, meets the frame at
    the 0.15 rad/s latch speed and is latched after 3.0 s."""
    latched_at, peak, near_shut = _close_from_60_degrees(world, draw_scene(world.config, seed=0))
    assert latched_at == pytest.approx(3.0, abs=0.05)
    assert world.door_angle() < 0.02
    assert peak == pytest.approx(0.71, abs=0.01)  # rad/s: a closer's sweep, not a free swing
    assert near_shut == pytest.approx(0.15, abs=0.01)  # the latch speed: no slam into the frame


def test_closing_door_does_not_bounce_open_after_latching(world):
    _reset_parked(world, door_angle=math.radians(60), latched=False)
    _run(world, 4.0)
    assert world.latched()
    angles = []
    for _ in range(10):
        world.step()
        angles.append(world.door_angle())
    assert max(angles) < 0.01


def test_handle_springs_back_when_released(world):
    _reset_parked(world)
    _press_handle(world, 2.0)
    _run(world, 0.5)
    assert world.handle_angle() < -0.8
    world.data.xfrc_applied[:] = 0.0
    _run(world, 1.0)
    assert world.handle_angle() > -0.02
    assert world.latched()


def _held_at_90_degrees(world: DoorWorld, force: float, seconds: float = 2.0) -> float:
    """Door angle (rad) after ``seconds`` of a steady ``force`` N pulling the grip point open,
    normal to the leaf, starting at rest at 90°."""
    _reset_parked(world, door_angle=math.radians(90), latched=False)
    m, d = world.model, world.data
    leaf = m.body(names.DOOR_BODY).id
    for _ in range(int(round(seconds / world.control_dt))):
        pull = -force * d.xmat[leaf].reshape(3, 3)[:, 0]  # the leaf's robot-side normal, as it swings
        d.xfrc_applied[leaf, :3] = pull
        d.xfrc_applied[leaf, 3:] = np.cross(d.site(names.HANDLE_GRIP_SITE).xpos - d.xipos[leaf], pull)
        world.step()
    return world.door_angle()


def test_holding_the_door_at_90_degrees_takes_about_17_newtons(world):
    """docs/simulation.md: about 17 N at the handle holds the door at 90° (a heavy closer); less
    lets it close, more opens it further (the hinge friction makes the band about 1 N wide)."""
    assert abs(math.degrees(_held_at_90_degrees(world, 17.5)) - 90.0) < 0.5
    assert math.degrees(_held_at_90_degrees(world, 15.0)) < 85.0
    assert math.degrees(_held_at_90_degrees(world, 20.0)) > 95.0


def _close_from_60_degrees(world: DoorWorld, scene) -> tuple[float | None, float, float]:
    """(latch time s or None, peak speed rad/s, speed within 0.05 rad of shut rad/s) of a door let go
    at 60°."""
    world.reset(dataclasses.replace(scene, start_x=-3.0))
    m, d = world.model, world.data
    d.eq_active[m.equality(names.LATCH_EQUALITY).id] = 0
    d.qpos[m.jnt_qposadr[m.joint(names.DOOR_HINGE_JOINT).id]] = math.radians(60)
    world.apply_action(world.hold_action())
    hinge_dof = m.jnt_dofadr[m.joint(names.DOOR_HINGE_JOINT).id]
    peak = near_shut = 0.0
    for step in range(int(round(6.0 / world.control_dt))):
        world.step()
        if world.latched():
            return (step + 1) * world.control_dt, peak, near_shut
        speed = abs(float(d.qvel[hinge_dof]))
        peak = max(peak, speed)
        if world.door_angle() < 0.05:
            near_shut = max(near_shut, speed)
    return None, peak, near_shut


def test_every_corner_of_the_papers_door_physics_self_closes_without_slamming(world):
    ranges = load_sim_config("paper").randomization.door_physics
    nominal = draw_scene(world.config, seed=0)
    for mass, damping, stiffness, friction in itertools.product(
        ranges.mass, ranges.hinge_damping, ranges.hinge_stiffness, ranges.hinge_frictionloss
    ):
        scene = dataclasses.replace(
            nominal, door_mass=mass, hinge_damping=damping, hinge_stiffness=stiffness, hinge_frictionloss=friction
        )
        latched_at, peak, near_shut = _close_from_60_degrees(world, scene)
        corner = (mass, damping, stiffness, friction)
        # docs/simulation.md: latched within 3.5 s, peak at most 0.98 rad/s, 0.18 rad/s near shut
        assert latched_at is not None and latched_at <= 3.5 + 1e-9, corner
        assert peak < 0.985 and near_shut < 0.185, corner
