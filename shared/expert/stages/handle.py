"""The right hand on the lever: ``reach`` onto it, ``grasp`` it, ``turn_handle`` until the latch frees."""

from __future__ import annotations

import numpy as np

from doorpass.expert.stages.base import FINISHED, ExpertFailure, Outcome, NeedsRecovery, Stage
from doorpass.expert.stages.motion import CLOSED
from doorpass.expert.stages.observation import Observation


class Reach(Stage):
    """The right hand moves onto its lever keypoint, the lever between its open pads."""

    name = "reach"

    def enter(self, obs: Observation) -> None:
        keypoint = self.keypoints.lever("right", 0.0, 0.0)
        self.motion.keyframe("right", keypoint, obs, speed=self.config.contact_speed_share)

    def step(self, obs: Observation) -> Outcome | None:
        s, motion = self.config, self.motion
        if motion.reached("right", obs, s.lever_reached_tol):
            return FINISHED
        if motion.scheduler.arrived("right") and self.seconds() > s.reach_time:
            off = float(np.linalg.norm(obs.tcp["right"] - motion.scheduler.world_pose("right", obs.base_pose)[0]))
            raise ExpertFailure(f"handle out of reach (hand {off * 100:.1f} cm off the lever)")
        return None


class Grasp(Stage):
    """The fingers close on the lever; closing on nothing is a missed grasp."""

    name = "grasp"

    def enter(self, obs: Observation) -> None:
        self.motion.scheduler.set_gripper("right", CLOSED)

    def step(self, obs: Observation) -> Outcome | None:
        s = self.config
        if self.seconds() < s.grip_settle:
            return None
        if obs.grippers["right"] > s.missed_grip:
            return NeedsRecovery("missed the lever")
        return FINISHED


class TurnHandle(Stage):
    """The hand turns the lever down about its pivot to ``handle_press`` until the latch frees."""

    name = "turn_handle"

    def enter(self, obs: Observation) -> None:
        keypoint = self.keypoints.lever("right", 0.0, self.config.handle_press)
        self.motion.keyframe("right", keypoint, obs, speed=self.config.turn_speed_share)

    def step(self, obs: Observation) -> Outcome | None:
        if self.keypoints.slipped("right", obs):
            return NeedsRecovery("grasp slipped while turning the handle")
        if not obs.latched and obs.handle_angle < -self.door.unlatch_angle:
            return FINISHED
        if self.motion.scheduler.arrived("right") and self.seconds() > self.config.turn_time:
            return NeedsRecovery("handle did not turn")
        return None
