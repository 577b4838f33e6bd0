"""The base MPC on its own: a simulated unicycle tracks the paths the stages ask for."""

from __future__ import annotations

import numpy as np
import pytest

from doorpass.expert.base_mpc import BaseMPC
from doorpass.expert.base_paths import along_polyline, concatenate, curve_onto_line, turn_in_place
from doorpass.expert.config import BaseMPCConfig

DT = 0.1


def drive(mpc: BaseMPC, pose: np.ndarray, steps: int, config: BaseMPCConfig, delay: int = 0):
    """Run the MPC against an exact unicycle (10 substeps) that executes each command ``delay``
    steps after it was issued; check every command's limits."""
    previous = np.zeros(2)
    poses = []
    on_the_way = [np.zeros(2)] * delay
    for _ in range(steps):
        command = mpc.step(mpc.predicted(pose))  # as the expert plans: for when the command runs
        assert command.solved
        u = np.array([command.v, command.omega])
        assert abs(u[0]) <= config.max_speed + 1e-9
        assert abs(u[1]) <= config.max_turn_rate + 1e-9
        assert abs(u[0] - previous[0]) <= config.max_accel * DT + 1e-9
        assert abs(u[1] - previous[1]) <= config.max_turn_accel * DT + 1e-9
        previous = u
        on_the_way.append(u)
        u = on_the_way.pop(0)
        for _ in range(10):
            pose = pose + np.array([u[0] * np.cos(pose[2]), u[0] * np.sin(pose[2]), u[1]]) * DT / 10
        poses.append(pose)
    return np.array(poses)


def cross_track(path, poses: np.ndarray) -> np.ndarray:
    return np.min(np.hypot(path.x[None] - poses[:, :1], path.y[None] - poses[:, 1:2]), axis=1)


def test_tracks_a_curved_path_from_an_offset_start():
    config = BaseMPCConfig()
    theta = np.linspace(0.0, np.pi / 2, 80)
    path = along_polyline(np.stack([1.5 * np.sin(theta), 1.5 * (1 - np.cos(theta))], 1), 0.4, 0.5, DT)
    mpc = BaseMPC(config, DT)
    mpc.follow(path)
    poses = drive(mpc, np.array([-0.1, 0.08, 0.15]), len(path) + 40, config)
    error = cross_track(path, poses)
    assert error[:5].max() > 0.05  # it did start off the path
    assert error[30:].max() < 0.03  # within a few cm once converged
    assert np.hypot(*(poses[-1, :2] - path.goal[:2])) < 0.02
    assert abs(poses[-1, 2] - path.goal[2]) < 0.05
    assert mpc.remaining_steps() == 0


def test_a_curve_onto_a_line_is_smooth_and_followed_onto_the_line():
    """The drive through's S-curve (left 0.3 rad, 0.11 m off the line): it leaves along the base's
    heading, arrives along +x, turns without a corner, and the base ends on the line, square to it."""
    config = BaseMPCConfig()
    start = np.array([-1.3, 0.17, 0.3])
    curve = curve_onto_line(start, (-0.7, 0.06), 0.3, 30)
    np.testing.assert_allclose(curve[[0, -1]], [start[:2], (-0.7, 0.06)])
    heading = np.unwrap(np.arctan2(*np.diff(curve, axis=0).T[::-1]))
    assert abs(heading[0] - 0.3) < 0.05 and abs(heading[-1]) < 0.05
    assert np.abs(np.diff(heading)).max() < 0.15  # no corner: the heading changes a little per point
    path = along_polyline(np.vstack([curve, [0.3, 0.06]]), 0.32, 0.3, DT)
    mpc = BaseMPC(config, DT)
    mpc.follow(path)
    poses = drive(mpc, start, len(path) + 20, config)
    beyond = poses[:, 0] > -0.45  # from where the base's front reaches the wall
    assert np.abs(poses[beyond, 1] - 0.06).max() < 0.01 and np.abs(poses[beyond, 2]).max() < 0.05


def test_backs_away_after_turning_in_place():
    config = BaseMPCConfig()
    start = np.array([0.0, 0.0, 0.0])
    back = np.array([[0.0, 0.0], [-0.8 * np.cos(0.8), -0.8 * np.sin(0.8)]])
    path = concatenate([turn_in_place(start, 0.8, 0.8, 1.5, DT), along_polyline(back, 0.3, 0.5, DT, reverse=True)])
    assert (path.v <= 1e-12).all() and path.v.min() < -0.2  # drives backwards
    mpc = BaseMPC(config, DT)
    mpc.follow(path)
    poses = drive(mpc, np.array([0.02, -0.02, 0.0]), len(path) + 40, config)
    assert np.hypot(*(poses[-1, :2] - path.goal[:2])) < 0.02
    assert abs(poses[-1, 2] - 0.8) < 0.03


def test_reference_waits_for_a_base_held_back():
    """A base that cannot move (a door resisting) does not make the reference run away."""
    config = BaseMPCConfig()
    path = along_polyline(np.array([[0.0, 0.0], [2.0, 0.0]]), 0.4, 0.5, DT)
    mpc = BaseMPC(config, DT)
    mpc.follow(path)
    for _ in range(50):
        mpc.step(np.array([0.0, 0.0, 0.0]))
    assert len(path) - 1 - mpc.remaining_steps() < 10


def test_zero_heading_keeps_the_sparsity_pattern():
    """sin(yaw) = 0 along a straight x path: the solver must keep solving after update(Ax=...)."""
    config = BaseMPCConfig()
    mpc = BaseMPC(config, DT)
    mpc.follow(along_polyline(np.array([[0.0, 0.0], [1.0, 0.0]]), 0.3, 0.5, DT))
    drive(mpc, np.array([0.0, 0.05, 0.0]), 30, config)


def test_path_of_other_period_is_refused():
    mpc = BaseMPC(BaseMPCConfig(), DT)
    with pytest.raises(ValueError, match="sampled every"):
        mpc.follow(along_polyline(np.array([[0.0, 0.0], [1.0, 0.0]]), 0.3, 0.5, 0.05))


@pytest.mark.parametrize("delay", [1, 2])
def test_a_command_delay_is_planned_for(delay):
    """A base that executes each command ``delay`` periods late: the MPC told of the delay (planning
    from the predicted pose) tracks the drive-through's curve as it tracks without one; one not told
    overshoots it."""
    config = BaseMPCConfig()
    path = along_polyline(np.vstack([curve_onto_line(np.zeros(3), (1.2, 0.3), 0.6, 40), [[2.4, 0.3]]]), 0.3, 0.4, DT)
    errors = {}
    for told in (0, delay):
        mpc = BaseMPC(config, DT, command_delay=told)
        mpc.follow(path)
        poses = drive(mpc, np.array([0.0, 0.0, 0.0]), len(path) + 30, config, delay=delay)
        errors[told] = cross_track(path, poses).max()
    assert errors[delay] < 0.01 < errors[0]
