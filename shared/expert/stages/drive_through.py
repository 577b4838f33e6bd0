"""``drive_through`` the doorway and ``clear`` of the wall."""

from __future__ import annotations

import numpy as np

from doorpass.expert.base_paths import along_polyline, curve_onto_line
from doorpass.expert.geometry import yaw_rotation
from doorpass.expert.stages.base import FINISHED, Outcome, NeedsRecovery, Stage, StageContext
from doorpass.expert.stages.observation import Observation


class DriveThrough(Stage):
    """The left hand first pushes the leaf ``drive_brace_lead`` wider than it found it and holds
    it there (the shoulder then passes the free edge even on a strong closer's door), while the
    right arm goes on folding; then the base drives forward along a smooth curve onto the
    doorway's line and straight through: no turn on the spot, which would swing the bracing hand
    off the leaf, and no corner, which the base would cut and overshoot toward the latch-side
    jamb. Once the base takes the brace out of reach the hand rides along off the leaf, and the
    leaf leans on the robot's side as it passes."""

    name = "drive_through"

    def __init__(self, context: StageContext) -> None:
        super().__init__(context)
        self.brace_angle = 0.0
        """Door angle the brace holds, rad (wider than when the stage began)."""
        self.driving = False
        """The base has set off (the brace had pushed the leaf to ``brace_angle``)."""
        self.bracing = True
        """The left hand still braces the leaf."""

    def enter(self, obs: Observation) -> None:
        self.brace_angle = obs.door_angle + self.config.drive_brace_lead
        self.driving = False
        self.bracing = True
        self.motion.mpc.stop()

    def step(self, obs: Observation) -> Outcome | None:
        s, motion = self.config, self.motion
        if self.bracing:
            brace = self.keypoints.brace(self.brace_angle, -s.brace_press, s.drive_brace_from_edge)
            motion.keyframe("left", brace, obs, speed=s.contact_speed_share)
        if not self.driving:
            if motion.scheduler.arrived("left"):
                self._set_off(obs)
            return None
        if self.bracing and motion.ik_error["left"] > s.brace_lost:
            # off the leaf, toward the robot, riding along; folding here would sweep into it
            position, rotation = motion.scheduler.world_pose("left", obs.base_pose)
            inward = yaw_rotation(obs.base_pose[2]) @ np.array([0.0, -s.brace_retreat, 0.0])
            motion.keyframe("left", (position + inward, rotation), obs, frame="base")
            self.bracing = False
        if obs.through_doorway:
            motion.stow("left")
            return FINISHED
        in_front = obs.base_pose[0] < s.committed_x  # past it, a closing door only meets its back
        if in_front and (obs.latched or obs.door_angle < s.shut_while_driving):
            return NeedsRecovery("door closed in front of the robot")
        return None

    def _set_off(self, obs: Observation) -> None:
        """The base's path from where it stands: a curve onto the doorway's line, then along it."""
        s, pose = self.config, obs.base_pose
        join = (pose[0] + 2 * s.drive_lead_in, s.doorway_y)
        curve = curve_onto_line(pose, join, s.drive_lead_in, s.drive_curve_points)
        points = np.vstack([curve, [s.exit_base_x, s.doorway_y]])
        self.motion.mpc.follow(along_polyline(points, s.drive_speed, s.drive_accel, self.motion.dt))
        self.driving = True


class Clear(Stage):
    """Past the wall: the arms fold and the base stops at the end of its path."""

    name = "clear"

    def step(self, obs: Observation) -> Outcome | None:
        if self.motion.base_arrived(obs, self.config.clear_position_tol) and self.motion.scheduler.arrived("left"):
            return FINISHED
        return None
