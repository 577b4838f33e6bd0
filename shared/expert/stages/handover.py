"""``handover``: the left hand takes the lever's outer end; the right lets go."""

from __future__ import annotations

from doorpass.expert.stages.base import FINISHED, Outcome, NeedsRecovery, Stage, StageContext
from doorpass.expert.stages.keypoints import LEVER_FREE_AXIS
from doorpass.expert.stages.motion import CLOSED, OPEN
from doorpass.expert.stages.observation import Observation


class Handover(Stage):
    """The right hand holds the door at ``pull_angle`` while the left arm ends its unfolding to
    ``left_ready`` (begun during the pull), moves onto the lever's keypoint and closes; then the
    right hand opens."""

    name = "handover"

    def __init__(self, context: StageContext) -> None:
        super().__init__(context)
        self.doing = self._unfold_left
        self.changed_at = 0
        """Step of the stage at which the last gripper command was given."""

    def enter(self, obs: Observation) -> None:
        self.doing = self._unfold_left
        self.motion.joint_move("left", self.config.left_ready)
        self.motion.weights["left"] = LEVER_FREE_AXIS

    def step(self, obs: Observation) -> Outcome | None:
        s = self.config
        if obs.door_angle < s.pull_angle - s.door_lost_margin:
            return NeedsRecovery("door pushed shut during the hand-over")
        keypoint = self.keypoints.lever("right", s.pull_angle, s.handle_press)
        self.motion.keyframe("right", keypoint, obs, speed=s.holding_speed_share)
        return self.doing(obs)

    def _unfold_left(self, obs: Observation) -> None:
        if self.motion.joint_move_done("left", self.config.joint_move_tol):
            self.motion.task_space("left")
            self.doing = self._to_pregrasp

    def _to_pregrasp(self, obs: Observation) -> None:
        keypoint = self.keypoints.lever("left", obs.door_angle, obs.handle_angle, self.config.pregrasp_standoff)
        self.motion.keyframe("left", keypoint, obs)
        if self.motion.scheduler.arrived("left"):
            self.doing = self._onto_lever

    def _onto_lever(self, obs: Observation) -> None:
        s, motion = self.config, self.motion
        keypoint = self.keypoints.lever("left", obs.door_angle, obs.handle_angle)
        motion.keyframe("left", keypoint, obs, speed=s.contact_speed_share)
        if motion.reached("left", obs, s.lever_reached_tol):
            motion.scheduler.set_gripper("left", CLOSED)
            self.changed_at, self.doing = self.steps, self._grip

    def _grip(self, obs: Observation) -> Outcome | None:
        s = self.config
        if self.seconds(self.changed_at) > s.grip_settle:
            if obs.grippers["left"] > s.missed_grip:
                return NeedsRecovery("left hand missed the lever")
            self.motion.scheduler.set_gripper("right", OPEN)
            self.changed_at, self.doing = self.steps, self._release_right
        return None

    def _release_right(self, obs: Observation) -> Outcome | None:
        if self.motion.scheduler.grippers_arrived() and self.seconds(self.changed_at) > self.config.release_settle:
            return FINISHED
        return None
