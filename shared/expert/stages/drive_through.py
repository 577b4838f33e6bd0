"""``drive_through`` the doorway and ``clear`` of the wall."""

from __future__ import annotations

import numpy as np

from doorpass.expert.base_paths import along_polyline, curve_onto_line
from doorpass.expert.geometry import yaw_rotation
from doorpass.expert.stages.base import FINISHED, Outcome, NeedsRecovery, Stage, StageContext
from doorpass.expert.stages.observation import Observation


class DriveThrough(Stage):
    """Forward along a smooth curve onto the doorway's line, then straight through: no turn on the
    spot, which would swing the bracing hand off the leaf, and no corner, which the base would cut
    and overshoot toward the latch-side jamb. The left hand presses the leaf's back face near the
    free edge, at the leaf's measured angle, until the base has taken it out of reach (about half
    a second into the drive); then it rides along off the leaf, and the leaf leans on the robot's
    side as it passes."""

    name = "drive_through"

    def __init__(self, context: StageContext) -> None:
        super().__init__(context)
        self.bracing = True
        """The left hand still presses the leaf."""

    def enter(self, obs: Observation) -> None:
        s, motion = self.config, self.motion
        self.bracing = True
        pose = obs.base_pose
        join = (pose[0] + 2 * s.drive_lead_in, s.doorway_y)
        curve = curve_onto_line(pose, join, s.drive_lead_in, s.drive_curve_points)
        points = np.vstack([curve, [s.exit_base_x, s.doorway_y]])
        motion.mpc.follow(along_polyline(points, s.drive_speed, s.drive_accel, motion.dt))

    def step(self, obs: Observation) -> Outcome | None:
        s, motion = self.config, self.motion
        if self.bracing:
            brace = self.keypoints.brace(obs.door_angle, -s.brace_press, s.drive_brace_from_edge)
            motion.keyframe("left", brace, obs)
            if motion.ik_error["left"] > s.brace_lost:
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


class Clear(Stage):
    """Past the wall: the arms fold and the base stops at the end of its path."""

    name = "clear"

    def step(self, obs: Observation) -> Outcome | None:
        if self.motion.base_arrived(obs, self.config.clear_position_tol) and self.motion.scheduler.arrived("left"):
            return FINISHED
        return None
