"""``pull_open``: the right hand pulls the lever along the door's arc while the base backs away."""

from __future__ import annotations

import numpy as np

from doorpass.expert.base_paths import along_polyline
from doorpass.expert.stages.base import FINISHED, DoorOpening, Outcome, NeedsRecovery, Stage, StageContext
from doorpass.expert.stages.observation import Observation


class PullOpen(Stage):
    """The hand's keyframe runs along the lever's arc a little ahead of the door, to ``pull_angle``;
    the base reverses along an arc that turns it toward the opening leaf (its heading falls by
    ``pull_turn``), backing as far as the handle comes toward it so the arm keeps its reach. The
    left arm stays folded until the door is past ``left_unfold_share`` of ``pull_angle``, then
    unfolds to ``left_ready`` for the hand-over."""

    name = "pull_open"

    def __init__(self, context: StageContext) -> None:
        super().__init__(context)
        self.backing = np.zeros(0)
        """(K,) how far the base backs away (m) by each door angle of ``angles``."""
        self.angles = np.zeros(0)
        """(K,) door angles, rad, 0 .. ``pull_angle``."""
        self.opening = DoorOpening()

    def enter(self, obs: Observation) -> None:
        s, motion = self.config, self.motion
        angles = np.linspace(0.0, s.pull_angle, s.pull_table_points)
        handle_x = np.array([self.keypoints.lever("right", a, s.handle_press)[0][0] for a in angles])
        self.backing = (handle_x[0] - handle_x) * s.pull_backing
        self.angles = angles
        self.context.pull_start = obs.base_pose.copy()
        self.opening.start(obs.door_angle, 0)
        distance = np.linspace(0.0, self.backing[-1], s.pull_path_points)
        yaw = obs.base_pose[2] + s.pull_turn * distance / distance[-1]
        step = np.diff(distance, prepend=0.0)
        x = obs.base_pose[0] - np.cumsum(np.cos(yaw) * step)
        y = obs.base_pose[1] - np.cumsum(np.sin(yaw) * step)
        motion.mpc.follow(along_polyline(np.stack([x, y], 1), s.pull_speed, s.pull_path_accel, motion.dt, reverse=True))

    def step(self, obs: Observation) -> Outcome | None:
        s, motion = self.config, self.motion
        if self.keypoints.slipped("right", obs):
            return NeedsRecovery("grasp slipped while pulling")
        if obs.latched:
            return NeedsRecovery("door shut again while pulling")
        if obs.door_angle > s.left_unfold_share * s.pull_angle:
            motion.joint_move("left", s.left_ready)
        self.opening.update(obs.door_angle, self.steps, s.pull_progress)
        if self.seconds(self.opening.best_step) > s.stall_time:
            if obs.door_angle >= s.pull_angle - s.pull_stall_margin and motion.base_arrived(obs, s.pull_end_tol):
                return FINISHED  # open far enough: the hand-over takes the lever where it is
            return NeedsRecovery("door stopped following the pull")
        # the door angle by which the handle has come as far toward the base as it has backed
        backed = float(np.linalg.norm(obs.base_pose[:2] - self.context.pull_start[:2]))
        matching = float(np.interp(backed, self.backing, self.angles))
        commanded = min(matching + s.pull_match_lead * s.pull_lead, obs.door_angle + s.pull_lead, s.pull_angle)
        keypoint = self.keypoints.lever("right", commanded, s.handle_press)
        motion.keyframe("right", keypoint, obs, speed=s.holding_speed_share)
        if obs.door_angle >= s.pull_angle - s.pull_end_margin and motion.base_arrived(obs, s.pull_end_tol):
            return FINISHED
        return None
