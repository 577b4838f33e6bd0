"""What the stages command, and how: hand keyframes (the task-space scheduler), arm postures and
joint-space moves (the IK's posture task), base paths (the MPC).

One :class:`RobotMotion` per expert; :meth:`RobotMotion.reset` starts an episode from the measured
state. The expert's control step then turns what the stages asked for into the action: the
scheduler moves the targets, the IK solves for the joints (:meth:`RobotMotion.take_ik`), the MPC
tracks the base path.
"""

from __future__ import annotations

import mujoco
import numpy as np

from doorpass.expert.base_mpc import BaseMPC
from doorpass.expert.base_paths import along_polyline, concatenate, turn_in_place
from doorpass.expert.config import BaseMPCConfig, ExpertConfig
from doorpass.expert.geometry import wrap_angle
from doorpass.expert.ik import DualArmIK, IKResult
from doorpass.expert.scheduler import TaskSpaceScheduler
from doorpass.expert.stages.observation import Observation
from doorpass.layout import ARMS
from doorpass.sim.config import ActionLimits
from doorpass.sim.world import home_arm_pose

OPEN, CLOSED = 0.0, 1.0
"""Finger commands."""


class RobotMotion:
    """The expert's planners for one model of the world and what the stages have asked of them
    this episode; ``limits`` are the world's action limits, ``dt`` its control period, s, and
    ``command_delay`` the control periods its commands take to be executed."""

    def __init__(
        self, model: mujoco.MjModel, limits: ActionLimits, dt: float, config: ExpertConfig, command_delay: int = 0
    ) -> None:
        self.dt = dt
        self.config = config.stages
        self.base_config = config.base_mpc
        """The MPC's limits as configured: paths are planned with these."""
        mpc_config = BaseMPCConfig(**vars(config.base_mpc))
        # the MPC itself never commands more than the world accepts
        mpc_config.max_speed = min(mpc_config.max_speed, limits.base_v[1], -limits.base_v[0])
        mpc_config.max_turn_rate = min(mpc_config.max_turn_rate, limits.base_omega[1], -limits.base_omega[0])
        self.mpc = BaseMPC(mpc_config, self.dt, command_delay)
        self.scheduler = TaskSpaceScheduler(config.scheduler, self.dt)
        self.ik = DualArmIK(model, config.ik, self.dt)
        self.home_posture = home_arm_pose("left")
        """Arm -> (6,) folded joints, rad (the expert plans for a left-hinged door)."""
        self.posture = dict(self.home_posture)
        """Arm -> (6,) the stage's preferred joints, rad (the IK's posture task)."""
        self.weights = {arm: np.ones(3) for arm in ARMS}
        """Arm -> (3,) IK orientation weights about the TCP's x, y, z."""
        self.joint_space: set[str] = set()
        """Arms moving in joint space straight to their posture (folding, unfolding)."""
        self.ik_arms = {arm: np.zeros(len(self.home_posture[arm])) for arm in ARMS}
        """Arm -> (6,) joint targets of the last IK solution, rad."""
        self.ik_error = {arm: 0.0 for arm in ARMS}
        """Arm -> distance left between the IK's TCP and its target after the last solve, m."""

    def reset(self, obs: Observation) -> None:
        """Start an episode from the measured (just reset) state: targets where the hands are."""
        self.home_posture = home_arm_pose("left")
        self.ik.reset(obs.qpos)
        self.scheduler.reset({arm: self.ik.tcp_pose(arm) for arm in ARMS}, self.config.lift, obs.grippers)
        self.mpc.reset()
        self.weights = {arm: np.ones(3) for arm in ARMS}
        self.joint_space = set()
        self.ik_arms = self.ik.arm_angles(obs.qpos)
        self.ik_error = {arm: 0.0 for arm in ARMS}
        self.posture = dict(self.home_posture)

    def take_ik(self, result: IKResult) -> None:
        """This step's IK solution: an arm moving in joint space has its task-space target wait
        where the move has its hand (so nothing jumps when it returns to task space)."""
        for arm in self.joint_space:
            self.scheduler.place(arm, *self.ik.tcp_pose(arm))
        self.ik_arms = result.arms
        self.ik_error = result.position_error

    # ------------------------------------------------------------------ hands
    def keyframe(
        self, arm: str, pose: tuple[np.ndarray, np.ndarray], obs: Observation, frame: str = "world", speed: float = 1.0
    ) -> None:
        """Send ``arm``'s target toward ``pose`` = (world position (3,) m, rotation (3, 3)) at
        ``speed`` times the scheduler's limits; ``frame="base"`` keeps it fixed to the base."""
        self.scheduler.set_keyframe(arm, pose[0], pose[1], obs.base_pose, frame=frame, speed_scale=speed)

    def reached(self, arm: str, obs: Observation, tol: float) -> bool:
        """The scheduled target is at its keyframe and the measured TCP within ``tol`` m of it."""
        target, _ = self.scheduler.world_pose(arm, obs.base_pose)
        return self.scheduler.arrived(arm) and float(np.linalg.norm(obs.tcp[arm] - target)) < tol

    def backed_off(self, arm: str, obs: Observation, distance: float) -> tuple[np.ndarray, np.ndarray]:
        """World pose of ``arm``'s current target moved ``distance`` m back along its approach axis."""
        position, rotation = self.scheduler.world_pose(arm, obs.base_pose)
        return position - distance * rotation[:, 2], rotation

    # ------------------------------------------------------------------ arms
    def joint_move(self, arm: str, joints) -> None:
        """Move ``arm`` in joint space to ``joints`` (6,) rad (unfold, fold)."""
        self.joint_space.add(arm)
        self.posture[arm] = np.asarray(joints, float)

    def joint_move_done(self, arm: str, tol: float) -> bool:
        """Every joint target of ``arm`` is within ``tol`` rad of its posture."""
        return float(np.max(np.abs(self.ik_arms[arm] - self.posture[arm]))) < tol

    def task_space(self, arm: str) -> None:
        """Back to task space from where the joint move left the hand."""
        self.joint_space.discard(arm)

    def stow(self, arm: str) -> None:
        """Fold ``arm`` back to its home pose."""
        self.weights[arm] = np.ones(3)
        self.joint_move(arm, self.home_posture[arm])

    # ------------------------------------------------------------------ base
    def drive(self, obs: Observation, goal_xy: tuple[float, float], final_yaw: float | None, speed: float) -> None:
        """Base path from where it is to ``goal_xy`` (m): turn toward it, drive at ``speed`` m/s
        (in reverse when it lies behind), turn to ``final_yaw`` (rad; ``None``: no last turn)."""
        s, c = self.config, self.base_config
        pose = obs.base_pose
        delta = np.asarray(goal_xy) - pose[:2]
        distance = float(np.linalg.norm(delta))
        parts = []
        if distance > s.min_drive:
            heading = float(np.arctan2(delta[1], delta[0]))
            reverse = abs(wrap_angle(heading - pose[2])) > np.pi / 2
            facing = heading + np.pi if reverse else heading
            parts.append(turn_in_place(pose, facing, s.turn_share * c.max_turn_rate, c.max_turn_accel, self.dt))
            accel = c.max_accel * s.drive_accel_share
            parts.append(along_polyline(np.array([pose[:2], goal_xy]), speed, accel, self.dt, reverse=reverse))
            end = np.array([goal_xy[0], goal_xy[1], facing])
        else:
            end = pose.copy()
        if final_yaw is not None:
            parts.append(turn_in_place(end, final_yaw, s.turn_share * c.max_turn_rate, c.max_turn_accel, self.dt))
        if parts:
            self.mpc.follow(concatenate(parts))

    def base_idle(self) -> bool:
        """No path, or the current path's reference has reached its goal."""
        return self.mpc.path is None or self.mpc.remaining_steps() == 0

    def base_arrived(self, obs: Observation, tol: float) -> bool:
        """The path is done and the base stopped on its goal: within ``tol`` m, ``base_yaw_tol``."""
        s = self.config
        path = self.mpc.path
        if path is None or self.mpc.remaining_steps() > 0:
            return False
        goal = path.goal
        return (
            float(np.linalg.norm(obs.base_pose[:2] - goal[:2])) < tol
            and abs(float(wrap_angle(obs.base_pose[2] - goal[2]))) < s.base_yaw_tol
            and obs.base_speed < s.base_stopped_speed
        )
