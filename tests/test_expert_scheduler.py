"""The task-space scheduler on its own: targets move smoothly, never jump, respect speed limits."""

from __future__ import annotations

import numpy as np

from doorpass.expert.config import SchedulerConfig
from doorpass.expert.geometry import rotation_exp, rotation_log
from doorpass.expert.scheduler import TaskSpaceScheduler

DT = 0.1
BASE = np.zeros(3)


def make() -> tuple[TaskSpaceScheduler, SchedulerConfig]:
    config = SchedulerConfig()
    scheduler = TaskSpaceScheduler(config, DT)
    scheduler.reset(
        {"left": (np.array([0.4, 0.3, 1.0]), np.eye(3)), "right": (np.array([0.4, -0.3, 1.0]), np.eye(3))},
        lift=0.2,
        grippers={"left": 0.0, "right": 0.0},
    )
    return scheduler, config


def test_targets_reach_keyframes_without_jumps_and_within_limits():
    scheduler, config = make()
    goals = [np.array([0.7, 0.1, 1.2]), np.array([0.3, 0.4, 0.8]), np.array([0.5, 0.0, 1.0])]
    goal_rotation = rotation_exp(np.array([0.0, 0.0, 1.2]))
    previous_position = scheduler.arms["left"].position.copy()
    previous_velocity = np.zeros(3)
    previous_rotation = scheduler.arms["left"].rotation.copy()
    for goal in goals:
        # keyframes change while the target is still moving (a stage switching mid-reach)
        scheduler.set_keyframe("left", goal, goal_rotation, BASE)
        scheduler.set_lift(0.35)
        for _ in range(30):
            scheduler.step()
            track = scheduler.arms["left"]
            step = np.linalg.norm(track.position - previous_position)
            assert step <= config.max_speed * DT + 1e-9
            velocity = (track.position - previous_position) / DT
            assert np.linalg.norm(velocity - previous_velocity) <= config.max_accel * DT * 1.2
            turn = np.linalg.norm(rotation_log(previous_rotation.T @ track.rotation))
            assert turn <= config.max_turn_rate * DT + 1e-9
            previous_position, previous_velocity = track.position.copy(), velocity
            previous_rotation = track.rotation.copy()
    for _ in range(40):
        scheduler.step()
    assert scheduler.arrived("left")
    np.testing.assert_allclose(scheduler.arms["left"].position, goals[-1], atol=1e-6)
    assert abs(scheduler.lift.value - 0.35) < 1e-9
    # the other arm had no new keyframe and never moved
    np.testing.assert_allclose(scheduler.arms["right"].position, [0.4, -0.3, 1.0])


def test_moving_keyframe_is_followed_under_the_speed_limit():
    """A handle on an opening door: the keyframe moves every step, the target follows smoothly."""
    scheduler, config = make()
    previous = scheduler.arms["right"].position.copy()
    for k in range(60):
        angle = 0.01 * k
        goal = np.array([0.4 + 0.8 * np.sin(angle), -0.3 - 0.8 * (1 - np.cos(angle)), 1.0])
        scheduler.set_keyframe("right", goal, np.eye(3), BASE, speed_scale=0.5)
        scheduler.step()
        position = scheduler.arms["right"].position
        assert np.linalg.norm(position - previous) <= 0.5 * config.max_speed * DT + 1e-9
        previous = position.copy()
    assert np.linalg.norm(previous - goal) < 0.03


def test_gripper_closes_at_its_rate():
    scheduler, config = make()
    scheduler.set_gripper("right", 1.0)
    values = []
    for _ in range(10):
        scheduler.step()
        values.append(scheduler.grippers["right"].value)
    assert np.all(np.diff([0.0, *values]) <= config.gripper_rate * DT + 1e-9)
    assert values[-1] == 1.0 and scheduler.grippers_arrived()


def test_base_frame_target_rides_with_the_base():
    """A folded arm's keyframe kept in the base frame moves with the base without lagging."""
    scheduler, _ = make()
    base = np.array([0.0, 0.0, 0.0])
    position, rotation = scheduler.world_pose("left", base)
    scheduler.set_keyframe("left", position, rotation, base, frame="base")
    for _ in range(20):
        base = base + np.array([0.04, 0.0, 0.02])
        scheduler.step()
    world_position, _ = scheduler.world_pose("left", base)
    c, s = np.cos(base[2]), np.sin(base[2])
    expected = np.array([base[0] + c * 0.4 - s * 0.3, base[1] + s * 0.4 + c * 0.3, 1.0])
    np.testing.assert_allclose(world_position, expected, atol=1e-9)
