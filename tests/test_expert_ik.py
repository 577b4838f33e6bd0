"""The mink IK on the simulation's own model: reaches what is reachable, keeps every limit."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from doorpass.expert.config import IKConfig, StageConfig
from doorpass.expert.door_model import DoorModel
from doorpass.expert.ik import DualArmIK
from doorpass.expert.stages import LEVER_FREE_AXIS
from doorpass.layout import ARMS
from doorpass.sim import names
from doorpass.sim.config import SimConfig
from doorpass.sim.scene import draw_scene
from doorpass.sim.world import DoorWorld

DT = 0.1


@pytest.fixture(scope="module")
def world() -> DoorWorld:
    world = DoorWorld(SimConfig())
    world.reset(draw_scene(world.config, 0))
    return world


def place(world: DoorWorld, base, right_arm) -> np.ndarray:
    m, d = world.model, world.data
    d.qpos[[m.joint(n).qposadr[0] for n in names.BASE_JOINTS]] = base
    d.qpos[[m.joint(n).qposadr[0] for n in names.arm_joints("right")]] = right_arm
    mujoco.mj_forward(m, d)
    return d.qpos.copy()


def arm_q(world: DoorWorld, q: np.ndarray, arm: str) -> np.ndarray:
    return q[[world.model.joint(n).qposadr[0] for n in names.arm_joints(arm)]]


def test_reaches_the_handle_within_millimetres_and_keeps_the_limits(world):
    config = IKConfig()
    stages = StageConfig()
    qpos = place(world, (-0.85, 0.0, 0.0), stages.right_ready)
    ik = DualArmIK(world.model, config, DT)
    ik.reset(qpos)
    ik.configuration.update(qpos)
    left = ik.tcp_pose("left")
    target = DoorModel(world.model).lever_keypoint(stages.right_lever_along, 0.0, 0.0, 0.05)
    posture = {arm: arm_q(world, qpos, arm) for arm in ARMS}
    previous = {arm: posture[arm].copy() for arm in ARMS}
    low = world.model.jnt_range[[world.model.joint(n).id for n in names.arm_joints("right")], 0]
    high = world.model.jnt_range[[world.model.joint(n).id for n in names.arm_joints("right")], 1]
    for _ in range(60):
        result = ik.solve(qpos, {"right": target, "left": left}, posture, 0.25, {"right": LEVER_FREE_AXIS})
        assert result.solved
        for arm in ARMS:  # joint speed limit, per control period
            assert np.all(np.abs(result.arms[arm] - previous[arm]) <= config.max_joint_speed * DT + 1e-6)
            previous[arm] = result.arms[arm]
        assert np.all(result.arms["right"] >= low - 1e-6) and np.all(result.arms["right"] <= high + 1e-6)
    assert result.position_error["right"] < 0.005
    assert result.position_error["left"] < 0.003  # the other hand held still
    # the pads' closing axis lines up with the lever's cross-section (heading about it is loose)
    rotation = ik.tcp_pose("right")[1]
    assert np.degrees(np.arccos(np.clip(rotation[:, 1] @ target[1][:, 1], -1, 1))) < 3.0
    # the base belongs to the MPC: IK never moves it
    base = [world.model.joint(n).qposadr[0] for n in names.BASE_JOINTS]
    np.testing.assert_allclose(ik.configuration.q[base], qpos[base])


def test_unreachable_target_fails_softly(world):
    """A target 1.5 m away: the IK keeps every limit, stays solved, and reports the distance."""
    qpos = place(world, (-0.85, 0.0, 0.0), StageConfig().right_ready)
    ik = DualArmIK(world.model, IKConfig(), DT)
    ik.reset(qpos)
    ik.configuration.update(qpos)
    left = ik.tcp_pose("left")
    far = (np.array([0.8, -1.5, 1.0]), np.eye(3))
    posture = {arm: arm_q(world, qpos, arm) for arm in ARMS}
    for _ in range(30):
        result = ik.solve(qpos, {"right": far, "left": left}, posture, 0.25)
        assert result.solved
    assert result.position_error["right"] > 0.5
    ranges = world.model.jnt_range[[world.model.joint(n).id for n in names.arm_joints("right")]]
    assert np.all(result.arms["right"] >= ranges[:, 0] - 1e-6) and np.all(result.arms["right"] <= ranges[:, 1] + 1e-6)


def test_arms_keep_apart(world):
    """Both hands sent to the same point: collision avoidance keeps them from meeting."""
    qpos = place(world, (-0.85, 0.0, 0.0), StageConfig().right_ready)
    ik = DualArmIK(world.model, IKConfig(), DT)
    ik.reset(qpos)
    ik.configuration.update(qpos)
    meet = (np.array([-0.45, 0.0, 1.0]), np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    posture = {arm: arm_q(world, qpos, arm) for arm in ARMS}
    for _ in range(60):
        result = ik.solve(qpos, {"right": meet, "left": meet}, posture, 0.25)
    left, right = ik.tcp_pose("left")[0], ik.tcp_pose("right")[0]
    assert np.linalg.norm(left - right) > 0.03
