"""The robot's interface as vectors: names and order of state, action and privileged entries.

This module is the one home of these layouts: the simulation fills them, the expert produces
actions in this order, the store keeps them, and the policies read their sizes from here.
``docs/robot-interface.md`` gives units and limits.
"""

from __future__ import annotations

CAMERAS: tuple[str, ...] = ("head", "left_wrist", "right_wrist")
"""Camera names; every image is (H, W, 3) uint8 with H, W from the sim config (180, 240)."""

ARM_JOINTS = 6
ARMS: tuple[str, ...] = ("left", "right")


def _arm(prefix: str) -> tuple[str, ...]:
    return tuple(f"{prefix}_arm_j{i}" for i in range(1, ARM_JOINTS + 1))


ACTION_NAMES: tuple[str, ...] = (
    "base_v",  # forward speed command, m/s
    "base_omega",  # turning rate command, rad/s
    "lift",  # lift (torso) height target, m
    *_arm("left"),  # joint position targets, rad
    "left_gripper",  # 0 = open, 1 = closed
    *_arm("right"),
    "right_gripper",
)
"""Action vector (17,): what a policy or the expert commands each control step."""

STATE_NAMES: tuple[str, ...] = (
    "odom_x",  # base position from odometry in the start frame, m
    "odom_y",
    "odom_yaw",  # rad
    "base_v",  # measured forward speed, m/s
    "base_omega",  # measured turning rate, rad/s
    "lift",  # lift height, m
    *_arm("left"),  # joint positions, rad
    "left_gripper",  # finger closure, 0 = open, 1 = closed
    *_arm("right"),
    "right_gripper",
)
"""Proprioceptive state (20,): what the robot knows about itself."""

PRIVILEGED_NAMES: tuple[str, ...] = (
    "door_angle",  # hinge angle, rad, 0 = shut, positive = open toward the robot
    "door_velocity",  # rad/s
    "handle_angle",  # lever rotation, rad, 0 = rest, negative = pressed down
    "latched",  # 1 while the latch holds the door shut
    "base_x",  # world pose of the base, m
    "base_y",
    "base_yaw",  # rad
    "handle_x",  # world position of the handle grip point, m
    "handle_y",
    "handle_z",
    "left_hand_to_handle_x",  # handle grip point minus the left TCP, world frame, m
    "left_hand_to_handle_y",
    "left_hand_to_handle_z",
    "right_hand_to_handle_x",  # handle grip point minus the right TCP, world frame, m
    "right_hand_to_handle_y",
    "right_hand_to_handle_z",
)
"""Privileged simulator state (16,): for the expert, analysis and the ``state`` policy preset only."""


def index(names: tuple[str, ...], name: str) -> int:
    """Position of ``name`` in a layout; raises ``KeyError`` naming the layout's entries."""
    try:
        return names.index(name)
    except ValueError:
        raise KeyError(f"'{name}' is not one of {names}") from None


POSITION_ACTIONS: tuple[str, ...] = ("lift", *_arm("left"), *_arm("right"))
"""Action entries that are position targets of a joint the state measures under the same name
(lift and arm joints): the ones a policy may predict relative to the measured position."""


def position_action_pairs() -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(indices in ``ACTION_NAMES``, indices in ``STATE_NAMES``) of :data:`POSITION_ACTIONS`."""
    return (
        tuple(ACTION_NAMES.index(n) for n in POSITION_ACTIONS),
        tuple(STATE_NAMES.index(n) for n in POSITION_ACTIONS),
    )
