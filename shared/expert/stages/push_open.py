"""``push_open``: the right hand goes round the free edge, pinches it and swings the door wide."""

from __future__ import annotations

from doorpass.expert.base_paths import turn_in_place
from doorpass.expert.geometry import wrap_angle
from doorpass.expert.stages.base import FINISHED, DoorOpening, Outcome, NeedsRecovery, Stage, StageContext
from doorpass.expert.stages.keypoints import LEVER_FREE_AXIS
from doorpass.expert.stages.motion import CLOSED, OPEN
from doorpass.expert.stages.observation import Observation


class PushOpen(Stage):
    """The right hand backs out of the lever, goes out beyond the free edge clear of the leaf's
    front face and pinches the edge; the left lets go and becomes a guard at the robot's side; the
    right hand swings the door to ``wide_angle`` while the base turns to keep the edge in front
    (the rest of the way at once when the arm has stood out of reach for ``stall_time``)."""

    name = "push_open"

    def __init__(self, context: StageContext) -> None:
        super().__init__(context)
        self.doing = self._back_out_of_lever
        self.changed_at = 0
        """Step of the stage at which the last gripper command was given."""
        self.opening = DoorOpening()
        """Since the swing began."""

    def enter(self, obs: Observation) -> None:
        self.doing = self._back_out_of_lever
        self.motion.weights["right"] = LEVER_FREE_AXIS  # loose about the closing axis (the leaf normal)

    def step(self, obs: Observation) -> Outcome | None:
        s = self.config
        outcome = self.doing(obs)
        if outcome is not None:
            return outcome
        if obs.door_angle < s.pull_angle - s.door_lost_margin:
            return NeedsRecovery("door pushed shut while swinging it open")
        return None

    def _back_out_of_lever(self, obs: Observation) -> None:
        s = self.config
        self.motion.keyframe("right", self.keypoints.lever("right", s.pull_angle, s.handle_press, s.lever_backout), obs)
        if self.motion.scheduler.arrived("right"):
            self.doing = self._beyond_edge

    def _beyond_edge(self, obs: Observation) -> None:
        """Clear of the leaf's front face, out beyond the free edge."""
        s = self.config
        position, rotation = self.keypoints.edge_pinch(obs.door_angle, s.edge_clearance)
        self.motion.keyframe("right", (position - s.edge_clearance * rotation[:, 1], rotation), obs)
        if self.motion.scheduler.arrived("right"):
            self.doing = self._beside_edge

    def _beside_edge(self, obs: Observation) -> None:
        """In line with the leaf, off its edge."""
        self.motion.keyframe("right", self.keypoints.edge_pinch(obs.door_angle, self.config.edge_clearance), obs)
        if self.motion.scheduler.arrived("right"):
            self.doing = self._onto_edge

    def _onto_edge(self, obs: Observation) -> None:
        """Slide the open pads over the edge and pinch."""
        s, motion = self.config, self.motion
        motion.keyframe("right", self.keypoints.edge_pinch(obs.door_angle, 0.0), obs, speed=s.contact_speed_share)
        if motion.reached("right", obs, s.edge_reached_tol):
            motion.scheduler.set_gripper("right", CLOSED)
            self.changed_at, self.doing = self.steps, self._pinch

    def _pinch(self, obs: Observation) -> None:
        if self.seconds(self.changed_at) > self.config.grip_settle:
            self.motion.scheduler.set_gripper("left", OPEN)
            self.changed_at, self.doing = self.steps, self._release_left

    def _release_left(self, obs: Observation) -> None:
        if self.seconds(self.changed_at) > self.config.release_settle:
            keypoint = self.keypoints.lever("left", obs.door_angle, obs.handle_angle, self.config.lever_backout)
            self.motion.keyframe("left", keypoint, obs)
            self.doing = self._left_to_guard

    def _left_to_guard(self, obs: Observation) -> None:
        if self.motion.scheduler.arrived("left"):
            self.motion.joint_move("left", self.config.left_guard)
            self.opening.start(obs.door_angle, self.steps)
            self.doing = self._swing

    def _swing(self, obs: Observation) -> Outcome | None:
        """Swing the door wide by its edge while the base turns to follow it."""
        s, motion = self.config, self.motion
        commanded = min(obs.door_angle + s.pull_lead, s.wide_angle)
        motion.keyframe("right", self.keypoints.edge_pinch(commanded, 0.0), obs, speed=s.swing_speed_share)
        self.opening.update(obs.door_angle, self.steps, s.pull_progress)
        out_of_reach = motion.ik_error["right"] > s.swing_reach_error
        if motion.base_idle():
            # the heading goes on from the pull's turn to swing_yaw as the door goes to wide_angle;
            # an arm that has stood out of reach for stall_time has the base turn the rest of the way
            # (the door short of min_wide_angle would not move again)
            stuck = out_of_reach and self.seconds(self.opening.best_step) > s.stall_time
            progress = 1.0 if stuck else (commanded - s.pull_angle) / max(s.wide_angle - s.pull_angle, 1e-6)
            yaw = self.context.pull_start[2] + s.pull_turn + progress * (s.swing_yaw - s.pull_turn)
            if abs(float(wrap_angle(yaw - obs.base_pose[2]))) > s.swing_yaw_tol:
                c = motion.base_config
                turn_rate = s.swing_turn_share * c.max_turn_rate
                motion.mpc.follow(turn_in_place(obs.base_pose, yaw, turn_rate, c.max_turn_accel, motion.dt))
        if obs.door_angle >= s.wide_angle - s.wide_end_margin or (out_of_reach and obs.door_angle >= s.min_wide_angle):
            return FINISHED
        return None
