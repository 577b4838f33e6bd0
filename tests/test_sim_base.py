"""The differential-drive base: unicycle tracking, lateral slip, odometry, the lift's speed limit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from doorpass.layout import ACTION_NAMES, PRIVILEGED_NAMES, STATE_NAMES, index
from doorpass.sim import DoorWorld, draw_scene, load_sim_config, names
from doorpass.sim.robot_spec import BASE_KV_LATERAL


@pytest.fixture(scope="module")
def world():
    world = DoorWorld(load_sim_config("none"))
    yield world
    world.close()


def _drive(world: DoorWorld, v: float, omega: float, seconds: float) -> list[float]:
    """Drive with (v, omega); returns the lateral speed of the base at each control step, m/s."""
    action = world.hold_action()
    action[index(ACTION_NAMES, "base_v")] = v
    action[index(ACTION_NAMES, "base_omega")] = omega
    world.apply_action(action)
    lateral = []
    for _ in range(int(round(seconds / world.control_dt))):
        world.step()
        yaw = world.privileged()[index(PRIVILEGED_NAMES, "base_yaw")]
        qvel = world.data.qvel[world.model.jnt_dofadr[[world.model.joint(j).id for j in names.BASE_JOINTS[:2]]]]
        lateral.append(abs(-math.sin(yaw) * qvel[0] + math.cos(yaw) * qvel[1]))
    return lateral


def _reset_in_open_floor(world: DoorWorld) -> None:
    """Nominal scene with the base started 3 m back from the wall, nothing in reach."""
    world.reset(dataclasses.replace(draw_scene(world.config, seed=0), start_x=-3.0))
    world.data.xfrc_applied[:] = 0.0


def test_lateral_slip_stays_under_1_cm_per_s_in_normal_driving(world):
    _reset_in_open_floor(world)
    slips = []
    for v, omega in ((0.3, 0.0), (0.3, 0.6), (-0.2, -0.8), (0.0, 1.0), (0.5, -0.5), (0.0, 0.0)):
        slips += _drive(world, v, omega, 1.5)
    assert max(slips) < 0.01
    assert world.stats.max_lateral_slip < 0.01


def test_lateral_slip_under_a_50_newton_side_push_is_push_over_side_grip(world):
    """The wheels' side grip is a finite gain: a steady side push slides the base at push / gain
    (50 N / 20000 N·s/m = 2.5 mm/s, docs/simulation.md), well under 1 cm/s."""
    _reset_in_open_floor(world)
    base = world.model.body(names.BASE_BODY).id
    world.data.xfrc_applied[base, :3] = (0.0, 50.0, 0.0)
    slips = _drive(world, 0.2, 0.0, 2.0)
    steady = slips[5:]
    assert min(steady) == pytest.approx(50.0 / BASE_KV_LATERAL, rel=0.05)
    assert max(steady) == pytest.approx(50.0 / BASE_KV_LATERAL, rel=0.05)
    assert world.stats.max_lateral_slip == pytest.approx(max(slips), rel=1e-3)  # the world measures it too


def test_base_tracks_the_unicycle_model(world):
    _reset_in_open_floor(world)
    v, omega, seconds = 0.3, 0.5, 3.0
    _drive(world, v, omega, seconds)
    state = world.state()
    x, y, yaw = (state[index(STATE_NAMES, n)] for n in ("odom_x", "odom_y", "odom_yaw"))
    # Exact unicycle arc from rest; the servos' spin-up costs a few centimetres at most.
    assert yaw == pytest.approx(omega * seconds, abs=0.05)
    assert x == pytest.approx(v / omega * math.sin(omega * seconds), abs=0.05)
    assert y == pytest.approx(v / omega * (1 - math.cos(omega * seconds)), abs=0.05)
    assert state[index(STATE_NAMES, "base_v")] == pytest.approx(v, abs=0.01)
    assert state[index(STATE_NAMES, "base_omega")] == pytest.approx(omega, abs=0.01)


def test_lift_and_joints_move_at_their_speed_limits(world):
    _reset_in_open_floor(world)
    action = world.hold_action()
    start = world.state()
    action[index(ACTION_NAMES, "lift")] = 0.5
    action[index(ACTION_NAMES, "left_arm_j1")] = start[index(STATE_NAMES, "left_arm_j1")] + 2.0
    world.apply_action(action)
    for _ in range(5):
        world.step()
    state = world.state()
    lift_moved = state[index(STATE_NAMES, "lift")] - start[index(STATE_NAMES, "lift")]
    joint_moved = state[index(STATE_NAMES, "left_arm_j1")] - start[index(STATE_NAMES, "left_arm_j1")]
    assert 0.02 < lift_moved <= 0.10 * 0.5 + 1e-3  # 0.10 m/s for 0.5 s
    assert 0.8 < joint_moved <= 3.14 * 0.5 + 1e-2  # 3.14 rad/s for 0.5 s


def test_robot_holds_still_under_the_hold_action(world):
    world.reset(draw_scene(world.config, seed=0))
    start = world.state()
    world.apply_action(world.hold_action())
    for _ in range(20):
        world.step()
    assert np.allclose(world.state(), start, atol=2e-3)  # no drift, sag or creep over 2 s


def test_control_rate_is_configurable_and_must_fit_the_physics_step():
    from doorpass.errors import ConfigError

    fast = DoorWorld(load_sim_config("none", ["control.control_hz=20"]))
    assert fast.substeps == 25 and fast.control_dt == pytest.approx(0.05)
    fast.reset(draw_scene(fast.config, 0))
    fast.apply_action(fast.hold_action())
    fast.step()
    assert fast.time == pytest.approx(0.05)
    with pytest.raises(ConfigError, match="control_hz"):
        DoorWorld(load_sim_config("none", ["control.control_hz=7"]))


def test_time_limit_shorter_than_one_control_period_is_refused():
    from doorpass.errors import ConfigError

    with pytest.raises(ConfigError, match="episode.time_limit=0.04 s"):
        DoorWorld(load_sim_config("none", ["episode.time_limit=0.04"]))
