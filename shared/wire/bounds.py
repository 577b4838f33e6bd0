"""Sane bounds of the numbers an observation carries: values beyond them are sensor faults.

They are looser than the robot's limits (``docs/robot-interface.md``), so a robot at a joint limit,
or a measurement a little past it, still passes; a value outside them is refused as ``out_of_range``.
"""

from __future__ import annotations

import numpy as np

from doorpass.layout import ACTION_NAMES, PRIVILEGED_NAMES, STATE_NAMES

_JOINT = 7.0  # rad: every RM65 joint range lies within +-6.28
_ODOMETRY = 1000.0  # m from the start pose
_BOUNDS: dict[str, tuple[float, float]] = {
    "odom_x": (-_ODOMETRY, _ODOMETRY),
    "odom_y": (-_ODOMETRY, _ODOMETRY),
    "odom_yaw": (-4.0, 4.0),  # wrapped to +-pi
    "base_v": (-5.0, 5.0),  # m/s
    "base_omega": (-10.0, 10.0),  # rad/s
    "lift": (-0.1, 1.0),  # m
    "left_gripper": (-0.1, 1.1),
    "right_gripper": (-0.1, 1.1),
    "door_angle": (-0.5, 2.5),  # rad
    "door_velocity": (-50.0, 50.0),  # rad/s
    "handle_angle": (-2.0, 1.0),  # rad
    "latched": (0.0, 1.0),
    "base_x": (-_ODOMETRY, _ODOMETRY),
    "base_y": (-_ODOMETRY, _ODOMETRY),
    "base_yaw": (-4.0, 4.0),
    "handle_x": (-_ODOMETRY, _ODOMETRY),
    "handle_y": (-_ODOMETRY, _ODOMETRY),
    "handle_z": (-_ODOMETRY, _ODOMETRY),
    **{f"{arm}_hand_to_handle_{axis}": (-_ODOMETRY, _ODOMETRY) for arm in ("left", "right") for axis in "xyz"},
}


_MEASURED_GRIPPER = (-1.0, 2.0)
"""A measured gripper closure (0 open .. 1 closed) may pass its travel: where the door leaf presses
on the open right hand (``push_open``, ``drive_through``) the simulated fingers give way, down to
-0.65 over 173 collected episodes. A commanded closure stays within -0.1 .. 1.1."""


def _table(names: tuple[str, ...], overrides: dict[str, tuple[float, float]] | None = None) -> np.ndarray:
    """(len(names), 2) float32: low and high of each entry (arm joints +-7 rad), ``overrides``
    first; float32 because the values checked against them are."""
    bounds = {**_BOUNDS, **(overrides or {})}
    return np.array([bounds.get(name, (-_JOINT, _JOINT)) for name in names], dtype=np.float32)


STATE_BOUNDS = _table(STATE_NAMES, {f"{arm}_gripper": _MEASURED_GRIPPER for arm in ("left", "right")})
"""(20, 2) sane low/high of the state entries."""
PRIVILEGED_BOUNDS = _table(PRIVILEGED_NAMES)
"""(16, 2) sane low/high of the privileged entries."""
ACTION_BOUNDS = _table(ACTION_NAMES)
"""(17, 2) sane low/high of an action row (a robot refuses a chunk beyond them)."""
