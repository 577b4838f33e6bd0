"""The mink IK on the simulation's own model: reaches what is reachable, keeps every limit."""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import pytest

from doorpass.expert.config import IKConfig, StageConfig
from doorpass.expert.door_model import DoorModel
from doorpass.expert.ik import DualArmIK
from doorpass.expert.stages.keypoints import LEVER_FREE_AXIS
from doorpass.layout import ARM_JOINTS, ARMS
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


def arm_geoms(model: mujoco.MjModel, arm: str) -> list[int]:
    """Colliding geoms of ``arm``'s links 2-6, gripper and fingers (what the IK keeps apart)."""
    links = names.arm_bodies(arm)[1:ARM_JOINTS]
    bodies = {model.body(b).id for b in (*links, names.gripper_body(arm), *names.finger_bodies(arm))}
    colliding = model.geom_contype | model.geom_conaffinity
    return [g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies and colliding[g]]


def test_reaches_the_handle_within_millimetres_and_keeps_the_limits(world):
    config = IKConfig()
    stages = StageConfig()
    qpos = place(world, (-0.85, 0.0, 0.0), stages.right_ready)
    ik = DualArmIK(world.model, config, DT)
    ik.reset(qpos)
    left = ik.tcp_pose("left")
    for arm in ARMS:  # until it solves, the IK's TCPs are the measured ones
        np.testing.assert_allclose(ik.tcp_pose(arm)[0], world.data.site(names.tcp_site(arm)).xpos, atol=1e-9)
    target = DoorModel(world.model).lever_keypoint(stages.right_lever_along, 0.0, 0.0, 0.05)
    posture = ik.arm_angles(qpos)
    np.testing.assert_array_equal(posture["right"], stages.right_ready)
    start_error = float(np.linalg.norm(ik.tcp_pose("right")[0] - target[0]))
    assert start_error > 0.02  # the hand has centimetres to go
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
    left = ik.tcp_pose("left")
    far = (np.array([0.8, -1.5, 1.0]), np.eye(3))
    posture = ik.arm_angles(qpos)
    for _ in range(30):
        result = ik.solve(qpos, {"right": far, "left": left}, posture, 0.25)
        assert result.solved
    assert result.position_error["right"] > 0.5
    ranges = world.model.jnt_range[[world.model.joint(n).id for n in names.arm_joints("right")]]
    assert np.all(result.arms["right"] >= ranges[:, 0] - 1e-6) and np.all(result.arms["right"] <= ranges[:, 1] + 1e-6)


def test_arms_keep_apart(world):
    """Both hands sent to the same point (orientation free): they come together until the
    collision limit holds them, and the arms never touch. The same targets without the limit put
    the hands into each other. (The limit bounds the approach speed of the closest points, so the
    configured margin itself is not always kept: here the arms come within about 4 mm.)"""
    config = IKConfig()
    qpos = place(world, (-0.85, 0.0, 0.0), StageConfig().right_ready)
    meet = np.array([-0.45, 0.0, 0.95])
    free = {arm: np.zeros(3) for arm in ARMS}
    left_geoms, right_geoms = arm_geoms(world.model, "left"), arm_geoms(world.model, "right")
    fromto = np.zeros(6)

    def closest_approach(ik: DualArmIK) -> tuple[float, float]:
        """(smallest distance between the arms' geoms, TCP gap at the end), m, over 40 steps."""
        ik.reset(qpos)
        targets = {arm: (meet, ik.tcp_pose("right")[1]) for arm in ARMS}
        posture = ik.arm_angles(qpos)
        smallest = np.inf
        for _ in range(40):
            result = ik.solve(qpos, targets, posture, 0.25, free)
            assert result.solved
            data = ik.configuration.data
            distance = min(
                mujoco.mj_geomDistance(world.model, data, a, b, 0.5, fromto) for a in left_geoms for b in right_geoms
            )
            smallest = min(smallest, distance)
        return smallest, float(np.linalg.norm(ik.tcp_pose("left")[0] - ik.tcp_pose("right")[0]))

    limited = DualArmIK(world.model, config, DT)
    smallest, gap = closest_approach(limited)
    assert gap < 0.02  # the targets pulled the hands together: the limit is what holds them
    assert smallest > 0.0
    unlimited = DualArmIK(world.model, config, DT)
    unlimited.limits = [limit for limit in unlimited.limits if not isinstance(limit, mink.CollisionAvoidanceLimit)]
    assert closest_approach(unlimited)[0] < 0.0
