"""The hold action: what a safe stop commands, and what a robot does when it has no action left.

Base still (v = 0, omega = 0), lift and arm joints at their measured positions, grippers as last
commanded (as measured when nothing was commanded yet): the robot stops where it is without
dropping what it holds.
"""

from __future__ import annotations

import numpy as np

from doorpass.layout import ACTION_NAMES, STATE_NAMES, position_action_pairs

_BASE = [ACTION_NAMES.index("base_v"), ACTION_NAMES.index("base_omega")]
_GRIPPERS = [ACTION_NAMES.index(n) for n in ("left_gripper", "right_gripper")]
_GRIPPER_STATE = [STATE_NAMES.index(n) for n in ("left_gripper", "right_gripper")]


def hold_action(state: np.ndarray, last_action: np.ndarray | None) -> np.ndarray:
    """(17,) float32 hold for measured ``state`` (20,) and the ``last_action`` (17,) commanded, if any."""
    action = np.zeros(len(ACTION_NAMES), dtype=np.float32)
    action_index, state_index = position_action_pairs()
    action[list(action_index)] = np.asarray(state, dtype=np.float32)[list(state_index)]
    action[_BASE] = 0.0
    source = np.asarray(state, dtype=np.float32)[_GRIPPER_STATE] if last_action is None else np.asarray(last_action)[_GRIPPERS]
    action[_GRIPPERS] = source
    return action
