"""The robot's actuation: the held command, servo targets moved at the speed limits, the base servos.

An action (17,) in :data:`doorpass.layout.ACTION_NAMES` order is validated, clamped and held for
the control period. Every physics substep the lift and arm targets move toward the commanded ones
at the joints' speed limits, the gripper openings at the finger speed, and the base's velocity
servos get (v, 0, omega): the lateral servo holds sideways speed at zero (the wheels' side grip).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dataclasses import dataclass, field

import numpy as np

from doorpass.layout import ACTION_NAMES, ARMS, index
from doorpass.sim import names
from doorpass.sim.config import ActionLimits
from doorpass.sim.robot_spec import FINGER_SPEED, FINGER_TRAVEL, LIFT_RANGE, LIFT_SPEED, RM65_JOINTS

if TYPE_CHECKING:
    import mujoco  # types only: these parts work on the model's and data's arrays

JOINT_LIMIT_MARGIN = 0.02
"""An arm joint within this of its range end (rad) at the end of a control step is a joint-limit event."""

SERVO_JOINTS: tuple[str, ...] = (names.LIFT_JOINT,) + tuple(j for arm in ARMS for j in names.arm_joints(arm))
"""The position-servoed joints in target order: lift, then the left arm, then the right arm."""

_JOINT_SLOTS = np.array([index(ACTION_NAMES, "lift")] + [index(ACTION_NAMES, n) for n in SERVO_JOINTS[1:]])
"""Where the servo targets sit in an action, in ``SERVO_JOINTS`` order."""
_GRIPPER_SLOTS = np.array([index(ACTION_NAMES, f"{a}_gripper") for a in ARMS])
_BASE_V = index(ACTION_NAMES, "base_v")
_BASE_OMEGA = index(ACTION_NAMES, "base_omega")


@dataclass
class Command:
    """The action held for the control period, as clamped."""

    base_v: float = 0.0
    """Forward speed, m/s."""
    base_omega: float = 0.0
    """Turning rate, rad/s."""
    joints: np.ndarray = field(default_factory=lambda: np.zeros(len(SERVO_JOINTS)))
    """(13,) lift (m) then left arm then right arm targets (rad), as commanded."""
    grippers: np.ndarray = field(default_factory=lambda: np.zeros(len(ARMS)))
    """(2,) left, right: 0 open .. 1 closed."""


class Actuation:
    """Servo targets and rate limits of the robot in ``model``; ``limits`` clamp the base command."""

    def __init__(self, model: mujoco.MjModel, limits: ActionLimits):
        m = self.model = model
        self.limits = limits
        self.servo_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in SERVO_JOINTS])
        """(13,) qpos addresses of the servoed joints, in ``SERVO_JOINTS`` order."""
        self._servo_act = np.array([m.actuator(n).id for n in (names.LIFT_ACTUATOR,) + SERVO_JOINTS[1:]])
        speeds = [LIFT_SPEED] + [s.speed for s in RM65_JOINTS] * 2
        self._servo_step = np.array(speeds) * m.opt.timestep
        self.servo_low = np.array([LIFT_RANGE[0]] + [-s.limit for s in RM65_JOINTS] * 2)
        self.servo_high = np.array([LIFT_RANGE[1]] + [s.limit for s in RM65_JOINTS] * 2)
        self.finger_qpos = np.array([[m.jnt_qposadr[m.joint(n).id] for n in names.finger_joints(a)] for a in ARMS])
        """(2, 2) qpos addresses of each gripper's two fingers (left, right)."""
        self._gripper_act = np.array([m.actuator(names.gripper_actuator(a)).id for a in ARMS])
        self._base_act = np.array([m.actuator(n).id for n in names.BASE_ACTUATORS])
        self._finger_step = FINGER_SPEED * m.opt.timestep
        arm_joints = [m.joint(n).id for n in SERVO_JOINTS[1:]]
        self._arm_qpos = self.servo_qpos[1:]
        self._arm_range = m.jnt_range[arm_joints].copy()
        self.command = Command()
        self.targets = np.zeros(len(SERVO_JOINTS))
        """(13,) servo targets now, moving toward the command at the speed limits."""
        self._openings = np.full(len(ARMS), FINGER_TRAVEL)
        """(2,) gripper opening targets now, m."""

    def reset(self, data: mujoco.MjData) -> None:
        """Hold the pose in ``data``: targets at the joints, grippers open, base still."""
        self.targets = data.qpos[self.servo_qpos].copy()
        self._openings = np.full(len(ARMS), FINGER_TRAVEL)
        self.command = Command(joints=self.targets.copy(), grippers=np.zeros(2))

    def apply(self, action: np.ndarray) -> np.ndarray:
        """Hold ``action`` (17,) for the next control period; returns it as clamped (:meth:`clamp`)."""
        clamped = self.clamp(action)
        self.command.base_v = float(clamped[_BASE_V])
        self.command.base_omega = float(clamped[_BASE_OMEGA])
        self.command.joints = clamped[_JOINT_SLOTS]
        self.command.grippers = clamped[_GRIPPER_SLOTS]
        return clamped

    def clamp(self, action: np.ndarray) -> np.ndarray:
        """``action`` (17,) as float64 within :meth:`action_limits`; a wrong shape or NaN raises
        ``ValueError``."""
        try:
            action = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be {len(ACTION_NAMES)} numbers in ACTION_NAMES order") from None
        if action.shape != (len(ACTION_NAMES),):
            raise ValueError(f"action must have shape ({len(ACTION_NAMES)},) in ACTION_NAMES order, got {action.shape}")
        if not np.all(np.isfinite(action)):
            bad = [ACTION_NAMES[i] for i in np.flatnonzero(~np.isfinite(action))]
            raise ValueError(f"action has non-finite entries: {', '.join(bad)}")
        low, high = self.action_limits()
        return np.clip(action, low, high)

    def action_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high), each (17,) in ``ACTION_NAMES`` order."""
        low = np.zeros(len(ACTION_NAMES))
        high = np.ones(len(ACTION_NAMES))
        low[_BASE_V], high[_BASE_V] = self.limits.base_v
        low[_BASE_OMEGA], high[_BASE_OMEGA] = self.limits.base_omega
        low[_JOINT_SLOTS] = self.servo_low
        high[_JOINT_SLOTS] = self.servo_high
        return low, high

    def hold_action(self) -> np.ndarray:
        """The action that keeps the robot where it is: base still, joints at their present targets."""
        action = np.zeros(len(ACTION_NAMES))
        action[_JOINT_SLOTS] = self.targets
        action[_GRIPPER_SLOTS] = self.command.grippers
        return action

    def advance(self) -> None:
        """One substep: move the targets toward the command by at most their speed limits."""
        gap = self.command.joints - self.targets
        self.targets += np.minimum(np.maximum(gap, -self._servo_step), self._servo_step)
        gap = FINGER_TRAVEL * (1.0 - self.command.grippers) - self._openings
        self._openings += np.minimum(np.maximum(gap, -self._finger_step), self._finger_step)

    def write_ctrl(self, data: mujoco.MjData) -> None:
        d = data
        d.ctrl[self._servo_act] = self.targets
        d.ctrl[self._gripper_act] = self._openings
        d.ctrl[self._base_act] = (self.command.base_v, 0.0, self.command.base_omega)

    def at_joint_limit(self, data: mujoco.MjData) -> bool:
        """True when an arm joint is within ``JOINT_LIMIT_MARGIN`` of either end of its range."""
        q = data.qpos[self._arm_qpos]
        low, high = self._arm_range[:, 0], self._arm_range[:, 1]
        return bool(np.any((q < low + JOINT_LIMIT_MARGIN) | (q > high - JOINT_LIMIT_MARGIN)))
