"""``approach``: the base to the grasp pose facing the door, the right hand in front of the lever."""

from __future__ import annotations

import numpy as np

from doorpass.expert.stages.base import FINISHED, Outcome, Stage, StageContext
from doorpass.expert.stages.keypoints import LEVER_FREE_AXIS
from doorpass.expert.stages.observation import Observation


class Approach(Stage):
    """With both arms held folded, the base turns to face the door and drives to the unfolding
    pose (``unfold_clearance`` behind the grasp pose: unfolding sweeps the hand wide, clear of the
    leaf), the right arm unfolds in joint space, the base creeps on to the grasp pose and the hand
    goes to its pre-grasp keypoint. After a recovery the arm is already on its way back to its
    reaching posture: straight to the grasp pose while it gets there, the hand going for the lever
    once the door has latched."""

    name = "approach"

    def __init__(self, context: StageContext) -> None:
        super().__init__(context)
        self.doing = self._to_unfolding_pose

    def enter(self, obs: Observation) -> None:
        s, motion = self.config, self.motion
        motion.scheduler.set_lift(s.lift)
        # folded arms are held in joint space, so they ride with the base (a task-space target
        # would stay where the base leaves it and pull the hand after it)
        motion.joint_move("left", motion.home_posture["left"])
        if "right" in motion.joint_space and np.allclose(motion.posture["right"], s.right_ready):
            self.doing = self._unfold
            motion.drive(obs, (s.grasp_base_x, s.grasp_base_y), s.grasp_base_yaw, s.approach_speed)
            return
        motion.joint_move("right", motion.home_posture["right"])
        self.doing = self._to_unfolding_pose
        unfolding_pose = (s.grasp_base_x - s.unfold_clearance, s.grasp_base_y)
        motion.drive(obs, unfolding_pose, s.grasp_base_yaw, s.approach_speed)

    def step(self, obs: Observation) -> Outcome | None:
        return self.doing(obs)

    def _to_unfolding_pose(self, obs: Observation) -> Outcome | None:
        if not self.motion.base_arrived(obs, self.config.base_position_tol):
            return None
        self.motion.joint_move("right", self.config.right_ready)
        self.doing = self._unfold
        return self._unfold(obs)

    def _unfold(self, obs: Observation) -> Outcome | None:
        s, motion = self.config, self.motion
        if not motion.joint_move_done("right", s.joint_move_tol):
            return None
        motion.task_space("right")
        motion.weights["right"] = LEVER_FREE_AXIS
        motion.posture["right"] = np.asarray(s.right_ready, float)
        if motion.mpc.path is None or motion.base_arrived(obs, s.base_position_tol):
            motion.drive(obs, (s.grasp_base_x, s.grasp_base_y), s.grasp_base_yaw, s.creep_speed)
        self.doing = self._to_pregrasp
        return self._to_pregrasp(obs)

    def _to_pregrasp(self, obs: Observation) -> Outcome | None:
        s, motion = self.config, self.motion
        if not obs.latched:  # after a recovery the door may still be swinging shut
            return None
        motion.keyframe("right", self.keypoints.lever("right", 0.0, 0.0, s.pregrasp_standoff), obs)
        if motion.base_arrived(obs, s.base_position_tol) and motion.scheduler.arrived("right"):
            return FINISHED
        return None
