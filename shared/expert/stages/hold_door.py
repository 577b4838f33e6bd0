"""``hold_door``: the left hand braces the leaf's back face; the right lets go and steps away."""

from __future__ import annotations

import numpy as np

from doorpass.expert.stages.base import FINISHED, Outcome, NeedsRecovery, Stage, StageContext
from doorpass.expert.stages.keypoints import PUSH_FREE_AXIS
from doorpass.expert.stages.motion import CLOSED, OPEN
from doorpass.expert.stages.observation import Observation


class HoldDoor(Stage):
    """The left hand, fingers closed and pointing down, reaches round the free edge and presses a
    finger on the leaf's back face (at the door angle found on entry); the right hand lets go,
    backs off the edge, steps ``fold_clearance`` off the back face toward the robot and starts to
    fold from there (folded from the edge, its path would sweep back over the edge and kick the
    leaf off the brace)."""

    name = "hold_door"

    def __init__(self, context: StageContext) -> None:
        super().__init__(context)
        self.doing = self._beyond_edge
        self.brace_angle = 0.0
        """Door angle the brace is placed for, rad (the angle on entry)."""
        self.released_at = 0
        """Step of the stage at which the right hand opened."""
        self.near_since = 0
        """Step of the stage since which the left hand has held near its point beyond the edge."""

    def enter(self, obs: Observation) -> None:
        self.doing = self._beyond_edge
        self.near_since = 0
        self.motion.task_space("left")
        self.motion.weights["left"] = PUSH_FREE_AXIS
        self.brace_angle = obs.door_angle

    def step(self, obs: Observation) -> Outcome | None:
        s = self.config
        outcome = self.doing(obs)
        if outcome is not None:
            return outcome
        if obs.door_angle < s.min_wide_angle - s.door_lost_margin:
            return NeedsRecovery("door pushed shut while bracing it")
        return None

    def _beyond_edge(self, obs: Observation) -> None:
        """Beyond the free edge, behind the leaf's plane (or as near as the arm gets)."""
        s, motion = self.config, self.motion
        motion.scheduler.set_gripper("left", CLOSED)
        motion.keyframe("left", self.keypoints.brace(self.brace_angle, s.edge_clearance, s.brace_from_edge), obs)
        if not motion.reached("left", obs, s.brace_near_tol):
            self.near_since = self.steps
        if motion.reached("left", obs, s.brace_reached_tol) or self.seconds(self.near_since) > s.brace_settle_time:
            self.doing = self._press

    def _press(self, obs: Observation) -> None:
        """A closed finger onto the back face, pressing."""
        s, motion = self.config, self.motion
        pressed = self.keypoints.brace(self.brace_angle, -s.brace_press, s.brace_from_edge)
        motion.keyframe("left", pressed, obs, speed=s.contact_speed_share)
        if motion.scheduler.arrived("left") and motion.ik_error["left"] < s.brace_press_error:
            motion.scheduler.set_gripper("right", OPEN)
            self.released_at, self.doing = self.steps, self._release_right

    def _release_right(self, obs: Observation) -> None:
        if self.seconds(self.released_at) > self.config.release_settle:
            self.motion.keyframe("right", self.motion.backed_off("right", obs, self.config.release_backoff), obs)
            self.doing = self._step_off_leaf

    def _step_off_leaf(self, obs: Observation) -> None:
        motion = self.motion
        if motion.scheduler.arrived("right"):
            position, rotation = motion.scheduler.world_pose("right", obs.base_pose)
            motion.weights["right"] = np.zeros(3)  # any heading: only the way out matters
            off_leaf = self.keypoints.back_face_normal(obs.door_angle) * self.config.fold_clearance
            motion.keyframe("right", (position + off_leaf, rotation), obs)
            self.doing = self._fold_right

    def _fold_right(self, obs: Observation) -> Outcome | None:
        if not self.motion.scheduler.arrived("right"):
            return None
        self.motion.stow("right")
        return FINISHED
