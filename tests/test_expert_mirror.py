"""A right-hinged door is planned as its left-hinged mirror image: the robot, the scene and the
expert's motion reflected."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from doorpass.expert.config import ExpertConfig
from doorpass.expert.stages.mirror import REFLECT, reflection
from doorpass.expert.stages.machine import DoorExpert
from doorpass.layout import ACTION_NAMES, ARMS, PRIVILEGED_NAMES, STATE_NAMES
from doorpass.sim import DoorWorld, draw_scene, load_sim_config, names
from doorpass.sim.door_geometry import PAPER_DOOR
from doorpass.sim.robot_spec import ARM_MIRROR_SIGNS
from doorpass.sim.scene_spec import compile_scene
from doorpass.sim.world import home_arm_pose

SMALL_IMAGES = ["images.height=24", "images.width=32"]
HELD_OUT_SEED = 13
"""A scene seed outside ``doorpass.seeding.TUNING_SEEDS``."""


def _qpos_address(model: mujoco.MjModel, joint: str) -> int:
    return int(model.jnt_qposadr[model.joint(joint).id])


def test_the_robot_is_its_own_mirror_image_with_the_arms_swapped():
    """Every link, gripper and finger of the right arm at ``ARM_MIRROR_SIGNS * q`` lies at the
    reflection of the left arm's at ``q``, its axes along the reflected axes and its gripper frame
    the reflected one, the fingers swapped."""
    model = compile_scene(load_sim_config("paper"), PAPER_DOOR)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    left_a, left_b = names.finger_joints("left")
    right_a, right_b = names.finger_joints("right")
    fingers = {arm: names.finger_bodies(arm) for arm in ARMS}
    pairs = [*zip(names.arm_bodies("left")[:-2], names.arm_bodies("right")[:-2])]  # links and palm
    pairs += [(fingers["left"][0], fingers["right"][1]), (fingers["left"][1], fingers["right"][0])]
    for _ in range(10):
        q = rng.uniform(-1.5, 1.5, 6)
        for joint, value in zip(names.arm_joints("left"), q):
            data.qpos[_qpos_address(model, joint)] = value
        for joint, value in zip(names.arm_joints("right"), np.array(ARM_MIRROR_SIGNS) * q):
            data.qpos[_qpos_address(model, joint)] = value
        for a, b, travel in ((left_a, right_b, 0.01), (left_b, right_a, 0.03)):
            data.qpos[_qpos_address(model, a)] = data.qpos[_qpos_address(model, b)] = travel
        mujoco.mj_kinematics(model, data)
        for left, right in pairs:
            l, r = model.body(left).id, model.body(right).id
            np.testing.assert_allclose(REFLECT @ data.xpos[l], data.xpos[r], atol=1e-12, err_msg=left)
            # each axis of the right frame along an axis of the reflected left one (a link's joint
            # axis reverses where its angle changes sign); the gripper's frame is the reflection
            reflected, actual = REFLECT @ data.xmat[l].reshape(3, 3), data.xmat[r].reshape(3, 3)
            np.testing.assert_allclose(np.abs(np.sum(reflected * actual, axis=0)), 1.0, atol=1e-12, err_msg=left)
        gripper = [model.body(names.gripper_body(arm)).id for arm in ARMS]
        reflected = REFLECT @ data.xmat[gripper[0]].reshape(3, 3) @ REFLECT
        np.testing.assert_allclose(reflected, data.xmat[gripper[1]].reshape(3, 3), atol=1e-12)
    tcp = [data.site_xpos[model.site(names.tcp_site(arm)).id] for arm in ARMS]
    np.testing.assert_allclose(REFLECT @ tcp[0], tcp[1], atol=1e-12)


def test_a_sign_flip_on_any_other_joint_breaks_the_mirror():
    """The signs are the only ones that work (the check above can fail)."""
    model = compile_scene(load_sim_config("paper"), PAPER_DOOR)
    data = mujoco.MjData(model)
    q = np.array([0.3, -0.5, 0.7, 0.4, -0.6, 0.8])
    for flipped in range(6):
        signs = np.array(ARM_MIRROR_SIGNS)
        signs[flipped] *= -1
        for joint, value in zip(names.arm_joints("left"), q):
            data.qpos[_qpos_address(model, joint)] = value
        for joint, value in zip(names.arm_joints("right"), signs * q):
            data.qpos[_qpos_address(model, joint)] = value
        mujoco.mj_kinematics(model, data)
        l, r = model.body(names.gripper_body("left")).id, model.body(names.gripper_body("right")).id
        reflected = REFLECT @ data.xmat[l].reshape(3, 3) @ REFLECT
        assert np.abs(reflected - data.xmat[r].reshape(3, 3)).max() > 0.1, flipped


def test_every_reflection_is_its_own_inverse_and_swaps_the_sides():
    for layout in (ACTION_NAMES, STATE_NAMES, PRIVILEGED_NAMES):
        source, sign = reflection(layout)
        vector = np.arange(1.0, len(layout) + 1)
        np.testing.assert_array_equal((vector[source] * sign)[source] * sign, vector)
    source, sign = reflection(ACTION_NAMES)
    assert ACTION_NAMES[source[ACTION_NAMES.index("left_gripper")]] == "right_gripper"
    assert sign[ACTION_NAMES.index("base_omega")] == -1 and sign[ACTION_NAMES.index("base_v")] == 1
    assert [sign[ACTION_NAMES.index(f"left_arm_j{k}")] for k in range(1, 7)] == list(ARM_MIRROR_SIGNS)


def test_a_right_hinged_scene_is_the_mirror_image_of_its_left_hinged_twin():
    scenes = {
        side: draw_scene(load_sim_config("varied", [f"randomization.geometry.hinge_sides=[{side}]"]), HELD_OUT_SEED)
        for side in ("left", "right")
    }
    left, right = scenes["left"], scenes["right"]
    assert (right.start_y, right.start_yaw) == (-left.start_y, -left.start_yaw) and left.start_yaw != 0
    assert right.geometry == dataclasses.replace(left.geometry, hinge_side="right")
    assert dataclasses.replace(right, start_y=left.start_y, start_yaw=left.start_yaw, geometry=left.geometry) == left
    folded = {side: home_arm_pose(side) for side in ("left", "right")}
    np.testing.assert_array_equal(folded["right"]["left"], np.array(ARM_MIRROR_SIGNS) * folded["left"]["right"])
    np.testing.assert_array_equal(folded["right"]["right"], np.array(ARM_MIRROR_SIGNS) * folded["left"]["left"])


@pytest.fixture(scope="module")
def twin_runs():
    """The first 60 control steps (6 s: the turn toward the door, the drive toward the grasp pose,
    the right arm unfolding) of the expert at the paper's door hinged on each side, scene seed
    ``HELD_OUT_SEED``: the (privileged, action) rows of each."""
    runs = {}
    for side in ("left", "right"):
        world = DoorWorld(load_sim_config("paper", [*SMALL_IMAGES, f"geometry.hinge_side={side}"]))
        world.reset(draw_scene(world.config, HELD_OUT_SEED))
        expert = DoorExpert(world, ExpertConfig())
        expert.reset()
        rows = []
        for _ in range(60):
            action = expert.act()
            rows.append((world.privileged(), action))
            world.apply_action(action)
            world.step()
        world.close()
        runs[side] = [np.array(column) for column in zip(*rows)]
    return runs


def test_the_expert_at_a_right_hinged_door_moves_as_the_mirror_image_of_its_left_hinged_run(twin_runs):
    """The same expert, the same scene reflected: every action and the world's state reflected,
    up to the contact solver's round-off (no contact is made in these steps but the fingers')."""
    (left_state, left_action), (right_state, right_action) = twin_runs["left"], twin_runs["right"]
    action_source, action_sign = reflection(ACTION_NAMES)
    state_source, state_sign = reflection(PRIVILEGED_NAMES)
    assert np.abs(left_action).max() > 0.3  # the robot moved
    np.testing.assert_allclose(right_action[:, action_source] * action_sign, left_action, atol=1e-4)
    np.testing.assert_allclose(right_state[:, state_source] * state_sign, left_state, atol=1e-4)
    base_yaw = PRIVILEGED_NAMES.index("base_yaw")
    assert np.ptp(left_state[:, base_yaw]) > 0.1  # the base turned: the sign of a turn is tested
