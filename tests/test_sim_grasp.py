"""The grippers hold the lever by contact and friction: they close on it, press it, drag the door.

The arm is placed with a small damped-least-squares IK written here (the expert has its own);
everything after that is physics: servos track joint targets, fingers squeeze, friction carries.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from doorpass.layout import ACTION_NAMES, STATE_NAMES, index
from doorpass.sim import DoorWorld, draw_scene, load_sim_config, names


def _solve_ik(world: DoorWorld, arm: str, pos: np.ndarray, mat: np.ndarray, with_lift: bool) -> dict[str, float]:
    """Joint values (arm joints, and the lift if asked) putting the arm's TCP at (pos, mat)."""
    m = world.model
    d = mujoco.MjData(m)
    d.qpos[:] = world.data.qpos
    joints = list(names.arm_joints(arm)) + ([names.LIFT_JOINT] if with_lift else [])
    ids = [m.joint(j).id for j in joints]
    qadr = m.jnt_qposadr[ids]
    dadr = m.jnt_dofadr[ids]
    site = m.site(names.tcp_site(arm)).id
    jacp = np.zeros((3, m.nv))
    jacr = np.zeros((3, m.nv))
    for _ in range(300):
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        current = d.site_xmat[site].reshape(3, 3)
        err_pos = pos - d.site_xpos[site]
        err_rot = 0.5 * sum(np.cross(current[:, i], mat[:, i]) for i in range(3))
        err = np.concatenate([err_pos, err_rot])
        if np.linalg.norm(err) < 1e-6:
            break
        mujoco.mj_jacSite(m, d, jacp, jacr, site)
        jac = np.vstack([jacp, jacr])[:, dadr]
        step = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err)
        d.qpos[qadr] = np.clip(d.qpos[qadr] + step, m.jnt_range[ids, 0], m.jnt_range[ids, 1])
    assert np.linalg.norm(err) < 1e-3, f"IK did not converge (error {np.linalg.norm(err):.4f})"
    return {j: float(d.qpos[a]) for j, a in zip(joints, qadr)}


def _command(world: DoorWorld, joints: dict[str, float], base_v: float = 0.0, grip: float | None = None) -> None:
    action = world.hold_action()
    for name, value in joints.items():
        action[index(ACTION_NAMES, name)] = value
    action[index(ACTION_NAMES, "base_v")] = base_v
    if grip is not None:
        action[index(ACTION_NAMES, "right_gripper")] = grip
    world.apply_action(action)


def _run(world: DoorWorld, seconds: float) -> None:
    for _ in range(int(round(seconds / world.control_dt))):
        world.step()


def _pad_forces(world: DoorWorld) -> list[float]:
    """Normal force of each right pad on the lever, N."""
    m, d = world.model, world.data
    lever = m.geom(names.HANDLE_GEOM).id
    forces = []
    wrench = np.zeros(6)
    for pad in (m.geom(g).id for g in names.pad_geoms("right")):
        total = 0.0
        for i in range(d.ncon):
            if {d.contact[i].geom1, d.contact[i].geom2} == {pad, lever}:
                mujoco.mj_contactForce(m, d, i, wrench)
                total += wrench[0]
        forces.append(total)
    return forces


def _finger_handle_force(world: DoorWorld) -> float:
    """Total normal force between the right fingers and the handle lever, N."""
    return sum(_pad_forces(world))


def _grasp_handle(world: DoorWorld) -> tuple[np.ndarray, np.ndarray]:
    """Reach the lever with the right hand and close the fingers; returns the grip frame
    (position (3,) m, rotation (3, 3))."""
    world.reset(draw_scene(world.config, seed=0))
    grip = world.data.site(names.HANDLE_GRIP_SITE)
    pos, mat = grip.xpos.copy(), grip.xmat.reshape(3, 3).copy()
    pregrasp = _solve_ik(world, "right", pos - 0.08 * mat[:, 2], mat, with_lift=True)
    _command(world, pregrasp)
    _run(world, 2.0)
    reach = _solve_ik(world, "right", pos, mat, with_lift=False)
    _command(world, reach)
    _run(world, 1.0)
    _command(world, {}, grip=1.0)
    _run(world, 1.0)
    return pos, mat


def _press_handle(world: DoorWorld, pos: np.ndarray, mat: np.ndarray, angle: float) -> None:
    """Turn the grip frame about the lever's pivot axis down to ``angle`` (rad, negative)."""
    pivot = world.data.body(names.HANDLE_BODY).xpos.copy()
    axis = world.data.xaxis[world.model.joint(names.HANDLE_JOINT).id].copy()
    for phi in np.linspace(0.0, angle, 10):
        rot = np.zeros(9)
        mujoco.mju_axisAngle2Quat(quat := np.zeros(4), axis, phi)
        mujoco.mju_quat2Mat(rot, quat)
        rot = rot.reshape(3, 3)
        target = _solve_ik(world, "right", pivot + rot @ (pos - pivot), rot @ mat, with_lift=False)
        _command(world, target)
        world.step()
    _run(world, 0.5)


@pytest.fixture(scope="module")
def world():
    world = DoorWorld(load_sim_config("none"))
    yield world
    world.close()


def test_fingers_close_on_the_lever_and_stop_at_it(world):
    _grasp_handle(world)
    closure = world.state()[index(STATE_NAMES, "right_gripper")]
    assert 0.55 < closure < 0.9  # the lever (22 mm) keeps the pads apart: no passing through
    assert _finger_handle_force(world) > 40.0  # both pads squeeze it
    # pads on the lever are the task: neither a watched contact nor an unintended one
    assert world.stats.contact_steps == world.stats.collision_events == 0


def test_gripper_turns_the_handle_and_drags_the_door_open(world):
    pos, mat = _grasp_handle(world)
    _press_handle(world, pos, mat, -0.75)
    assert world.handle_angle() < -world.config.door.unlatch_angle
    assert not world.latched()
    _command(world, {}, base_v=-0.12)
    _run(world, 2.0)
    assert world.door_angle() > 0.15  # the door came along through friction at the pads
    assert _finger_handle_force(world) > 20.0


def test_open_gripper_lets_go_and_the_door_relatches(world):
    pos, mat = _grasp_handle(world)
    _press_handle(world, pos, mat, -0.75)
    assert not world.latched()
    _command(world, {}, grip=0.0)
    _run(world, 0.8)
    _command(world, {}, base_v=-0.12)
    _run(world, 2.0)
    assert world.door_angle() < 0.02
    assert world.latched()
    assert world.handle_angle() > -0.05


@pytest.mark.parametrize("lateral, longitudinal", [(0.87, -0.03), (0.93, 0.03), (0.93, -0.03)])
def test_right_hand_reaches_the_grip_frame_from_the_papers_start_distances(world, lateral, longitudinal):
    """Facing the door, from the ends of the paper's start ranges, with the lift's help."""
    scene = draw_scene(world.config, seed=0)
    world.reset(dataclasses.replace(scene, start_x=-lateral, start_y=longitudinal))
    grip = world.data.site(names.HANDLE_GRIP_SITE)
    # _solve_ik fails the test unless the TCP reaches the grip frame within 1 mm / 1 mrad
    _solve_ik(world, "right", grip.xpos.copy(), grip.xmat.reshape(3, 3).copy(), with_lift=True)


def test_each_pad_squeezes_the_lever_with_the_grip_force(world):
    _grasp_handle(world)
    forces = _pad_forces(world)
    assert all(40.0 < f < 65.0 for f in forces), forces  # about 50 N each (robot_spec.FINGER_KP)


def test_a_size_4_closer_drags_no_lever_out_of_the_pads():
    """The heaviest closer the expert is rated for pulls on the held lever while the base backs
    away: the lever stays where the pads hold it (MuJoCo's soft contacts crept here, 8 mm/s)."""
    world = DoorWorld(load_sim_config("closer", ["closer.sizes=[4, 4]", "randomization.start_pose=false"]))
    try:
        pos, mat = _grasp_handle(world)
        _press_handle(world, pos, mat, -0.75)
        assert not world.latched()
        grip = world.data.site(names.HANDLE_GRIP_SITE)
        tcp = world.data.site(names.tcp_site("right"))
        _command(world, {}, base_v=-0.12)
        drift = []
        for _ in range(int(round(2.5 / world.control_dt))):
            world.step()
            drift.append(float(np.linalg.norm(tcp.xpos - grip.xpos)))
        assert world.door_angle() > 0.15  # the heavy door came along
        assert max(drift) < 0.015, f"the lever slid {max(drift) * 1000:.0f} mm in the pads"
    finally:
        world.close()
