"""Typed configuration of the expert; the defaults are the values used for the paper's data.

One home per parameter: the stages, the scheduler, the IK and the MPC read their values from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class BaseMPCConfig:
    """Linear MPC of the unicycle base (units SI: m, rad, s)."""

    horizon: int = 25
    """Prediction steps N (each one control period)."""
    position_weight: float = 20.0
    """Cost per m^2 of position error, per step."""
    yaw_weight: float = 6.0
    """Cost per rad^2 of heading error, per step."""
    terminal_factor: float = 5.0
    """Terminal state cost as a multiple of the stage cost."""
    speed_weight: float = 0.5
    """Cost per (m/s)^2 of deviation from the reference speed."""
    turn_weight: float = 0.1
    """Cost per (rad/s)^2 of deviation from the reference turning rate."""
    max_speed: float = 0.5
    """|v| limit, m/s."""
    max_turn_rate: float = 1.0
    """|omega| limit, rad/s."""
    max_accel: float = 0.6
    """|dv/dt| limit, m/s^2."""
    max_turn_accel: float = 2.0
    """|domega/dt| limit, rad/s^2."""
    pause_distance: float = 0.08
    """The reference waits while the base is farther than this behind it along the path, m."""
    pause_yaw: float = 0.25
    """... or off its heading by more than this, rad."""


@dataclass
class SchedulerConfig:
    """Task-space scheduler: how fast end-effector targets move toward their keyframes."""

    max_speed: float = 0.35
    """Gripper target speed limit, m/s."""
    max_accel: float = 1.0
    """Gripper target acceleration limit, m/s^2."""
    max_turn_rate: float = 1.2
    """Gripper target rotation-rate limit, rad/s."""
    max_lift_speed: float = 0.1
    """Lift target speed limit, m/s."""
    gripper_rate: float = 2.5
    """Gripper command change per second (0 = open, 1 = closed)."""
    ramp_time: float = 0.25
    """Time the lift target and a gripper target's rotation take to reach full rate from rest, s."""
    arrived_distance: float = 0.005
    """A gripper target has arrived when it is this near its keyframe, m ..."""
    arrived_angle: float = 0.03
    """... turned this near its orientation, rad ..."""
    arrived_speed: float = 0.02
    """... and slower than this, m/s."""


@dataclass
class IKConfig:
    """Differential IK of both arms and the lift with mink (base joints frozen: the MPC owns them)."""

    position_cost: float = 1.0
    """Gripper frame task cost per m of position error."""
    orientation_cost: float = 0.3
    """Gripper frame task cost per rad of orientation error."""
    posture_cost: float = 0.02
    """Posture task cost per rad (per m for the lift) away from the stage's preferred posture."""
    lift_posture_cost: float = 0.5
    """Posture cost of the lift: it follows the stage's preferred height unless an arm needs it."""
    joint_space_cost: float = 1.0
    """Posture cost per rad of an arm moving in joint space (folding, unfolding)."""
    damping: float = 1e-3
    """Levenberg-Marquardt damping of the IK least squares."""
    iterations: int = 2
    """IK solves per control step (each integrates its solution over 1/iterations of the period)."""
    max_joint_speed: float = 1.8
    """Arm joint speed limit the expert keeps to, rad/s (below the RM65's 3.1-3.9 rad/s)."""
    max_lift_speed: float = 0.1
    """Lift speed limit, m/s."""
    collision_margin: float = 0.008
    """Smallest distance kept between the arms and between an arm and the door frame, m."""
    collision_detection: float = 0.08
    """Distance at which a pair starts to be constrained, m."""


@dataclass
class StageConfig:
    """Where and how far each stage goes (world frame: the wall's robot-side face is x = 0).

    Places are the paper's door's; :func:`doorpass.expert.door_fit.fit_to_door` moves them for a
    door of another shape."""

    approach_speed: float = 0.3
    """Base speed of the approach, m/s."""
    creep_speed: float = 0.22
    """Base speed of the last stretch to the grasp pose, m/s."""
    pull_speed: float = 0.14
    """Base speed backing away while the door is pulled open, m/s."""
    grip_settle: float = 0.6
    """Time given to fingers closing on the lever or the leaf before the hold is trusted, s."""
    release_settle: float = 0.35
    """Time given to fingers opening before the hand moves away, s."""
    grasp_base_x: float = -0.85
    """Base x while grasping and turning the handle, m."""
    grasp_base_y: float = 0.0
    """Base y while grasping, m (the doorway centre is y = 0)."""
    grasp_base_yaw: float = 0.0
    """Base heading while grasping, rad (0 faces the door)."""
    unfold_clearance: float = 0.2
    """The right arm unfolds with the base this much farther back than the grasp pose, m (the
    unfolding sweeps the hand wide; it must not catch the leaf's edge)."""
    pull_backing: float = 1.0
    """While pulling, the base backs away this fraction of the handle's travel toward it."""
    pull_turn: float = -0.5
    """Heading change of the base over the pull, rad (it turns to follow the leaf)."""
    pull_angle: float = 0.75
    """Door angle the grasping arm pulls to before the hand-over, rad."""
    pull_lead: float = 0.1
    """How far the pulling hand's keyframe may run ahead of the measured door angle, rad."""
    wide_angle: float = 1.62
    """Door angle the right hand swings the door to by its edge, rad: past square, so the leaf
    lies along the wall beside the doorway and the robot is on its far side."""
    min_wide_angle: float = 1.4
    """... or at least this far, where the right arm runs out of reach, rad."""
    swing_yaw: float = 0.3
    """Base heading at the end of the swing, rad (it turns to keep the edge in front of it)."""
    doorway_y: float = 0.08
    """Lateral position the base drives through the doorway at, m (the opened leaf lies along the
    hinge side, y > 0.4; the latch-side jamb is at y = -0.45)."""
    drive_lead_in: float = 0.45
    """The drive through curves onto the doorway's line, which it joins twice this far ahead of
    where it starts (in x), leaving along the base's heading and arriving along the line, its
    tangents this long, m (a shorter curve turns the base fast enough to swing the brace off the
    leaf)."""
    drive_speed: float = 0.32
    """Speed of the drive through, m/s."""
    exit_base_x: float = 0.85
    """Base x the drive through ends at, m (the base is then wholly past the wall)."""
    right_lever_along: float = 0.06
    """Right (grasping) hand's keypoint on the lever, from the pivot, m."""
    left_lever_along: float = 0.115
    """Left hand's keypoint on the lever during the hand-over, m."""
    grasp_depth: float = 0.015
    """TCP beyond the lever's axis along the approach so the lever sits between the pads, m."""
    pregrasp_standoff: float = 0.10
    """Keypoint distance in front of the lever before the final approach, m."""
    handle_press: float = -0.7
    """Lever angle the hand presses the handle to, rad (beyond the door's ``unlatch_angle``,
    :class:`doorpass.sim.config.DoorConfig`, where the latch frees)."""
    pinch_depth: float = 0.03
    """The right hand pinches the leaf this far in from its free edge, m (TCP position)."""
    edge_clearance: float = 0.08
    """On its way to the edge the right hand keeps this far off the leaf's front face and edge, m."""
    pinch_height: float = 0.8
    """Height of the edge pinch above the floor, m (below the lever)."""
    brace_from_edge: float = 0.08
    """The left hand braces the leaf's back face this far in from the free edge, m."""
    brace_height: float = 0.95
    """... at this height, m."""
    brace_press: float = 0.015
    """The brace's keypoint lies this far inside the leaf, so it presses, m."""
    drive_brace_from_edge: float = 0.06
    """While driving, the brace presses the back face this far in from the free edge, m ..."""
    drive_brace_lead: float = 0.10
    """... having pushed the leaf this much wider than ``hold_door`` left it before the base sets
    off, rad (a strong closer would otherwise hold the leaf where the left shoulder meets it)."""
    brace_lost: float = 0.08
    """IK error of the brace while driving beyond which the hand gives up the leaf, m."""
    brace_retreat: float = 0.12
    """Giving up the brace, the hand moves this far in toward the robot and rides along, m."""
    committed_x: float = -0.4
    """Base x past which the drive through goes on whatever the door does (the front of the base
    is in the doorway), m."""
    shut_while_driving: float = 0.5
    """Door angle below which the drive through is abandoned (door closed in front), rad."""
    left_guard: tuple[float, ...] = (-1.14, -1.54, -2.16, 0.41, -1.4, 0.0)
    """Left arm joints (rad) of the guard pose: hand out at the robot's left (about 0.25 m ahead,
    0.3 m aside), palm outward, so the closing leaf rests on it during the drive through."""
    lift: float = 0.25
    """Preferred lift height, m."""
    right_ready: tuple[float, ...] = (-1.52, -1.07, 1.14, -0.04, 1.57, 0.0)
    """Right arm joints (rad) in front of the handle, unfolded to in joint space before reaching."""
    left_ready: tuple[float, ...] = (-0.57, 0.02, -2.15, -2.31, -1.76, 1.64)
    """Left arm joints (rad) in front of the opened door's lever, before the hand-over."""
    left_unfold_share: float = 0.6
    """The left arm stays folded while the door is pulled open until the door is past this share
    of ``pull_angle``, then unfolds to ``left_ready`` (from 0.3 of it on, pulls of tuning doors
    slipped or stalled)."""
    stall_time: float = 2.5
    """A door that has not opened further for this long while being pulled is given up on; while
    swung with the right arm out of reach, the base turns the rest of the way to ``swing_yaw``, s."""
    slip_distance: float = 0.035
    """TCP farther than this from its lever keypoint counts as a slipped grasp, m."""
    door_lost_margin: float = 0.25
    """Door angle this far below what the stage holds it at counts as the door pushed shut, rad."""
    stage_timeout: float = 20.0
    """Longest time one stage may take before the expert gives up on it, s."""
    max_recoveries: int = 3
    """Recoveries (back to an earlier stage) allowed per episode before it is reported failed."""

    # -- how the base drives (every stage's paths; ``max_*`` limits are ``BaseMPCConfig``'s)
    turn_share: float = 0.6
    """Turns on the spot before and after a drive use this share of the MPC's turn-rate limit."""
    drive_accel_share: float = 0.5
    """Drives to a goal speed up and brake with this share of the MPC's acceleration limit."""
    min_drive: float = 0.02
    """A goal nearer than this is only turned at, not driven to, m."""
    base_position_tol: float = 0.03
    """The base has arrived when its path is done and it is this near the path's goal, m ..."""
    base_yaw_tol: float = 0.05
    """... off the goal's heading by less than this, rad ..."""
    base_stopped_speed: float = 0.03
    """... and slower than this, m/s."""
    pull_end_tol: float = 0.05
    """Position tolerance of the base's arrival at the end of the pull, m (the door tugs on it)."""
    clear_position_tol: float = 0.08
    """Position tolerance of the base's stop past the wall, m."""

    # -- how the hands move
    joint_move_tol: float = 0.03
    """A joint-space move is done when every joint is this near its posture, rad."""
    contact_speed_share: float = 0.4
    """Share of the scheduler's speed limits for the last moves onto the lever, the edge and the
    leaf's back face."""
    turn_speed_share: float = 0.3
    """Share of the scheduler's speed limits while turning the handle down."""
    holding_speed_share: float = 0.6
    """Share of the scheduler's speed limits for the hand that pulls and holds the lever."""
    swing_speed_share: float = 0.5
    """Share of the scheduler's speed limits for the hand that swings the door by its edge."""
    lever_reached_tol: float = 0.012
    """A hand is on its lever keypoint when its TCP is this near it (target arrived), m."""
    edge_reached_tol: float = 0.025
    """... on the leaf's edge, m (the open pads leave 2 cm either side of the leaf)."""
    brace_reached_tol: float = 0.03
    """... beyond the free edge, ready to brace, m."""
    brace_near_tol: float = 0.06
    """A hand held this near its point beyond the free edge for ``brace_settle_time`` braces from
    where it is (the arm's wrist at its limit stops it short on some doors), m."""
    brace_settle_time: float = 2.0
    """How long the hand holds within ``brace_near_tol`` before it braces from there, s."""
    lever_backout: float = 0.12
    """Leaving the lever, a hand backs out this far along its approach axis, m."""
    release_backoff: float = 0.06
    """Having let go of the leaf's edge, the right hand backs off this far along its approach, m."""
    fold_clearance: float = 0.12
    """... then steps this far off the leaf's back face before it folds, m."""
    recover_backoff: float = 0.10
    """Recovering, both hands back off this far along their approach axes, m."""

    # -- when a stage has succeeded or failed
    missed_grip: float = 0.97
    """Fingers closed beyond this (0 open, 1 closed) once ``grip_settle`` is over hold nothing."""
    reach_time: float = 4.0
    """A hand whose target has arrived but that is still not on the lever this long after the
    reach began cannot reach the handle, s."""
    turn_time: float = 4.0
    """A handle that has not freed the latch this long after its turn began did not turn, s."""
    pull_progress: float = 0.01
    """The pulled or swung door counts as opening further when it passes its best angle by this
    much, rad."""
    pull_match_lead: float = 0.5
    """The pulling hand's keyframe runs at most this share of ``pull_lead`` ahead of the door angle
    that matches how far the base has backed."""
    pull_end_margin: float = 0.06
    """The pull is done within this of ``pull_angle``, rad, once the base has backed all the way (the
    arm alone does not pull a strong closer's door further: pushed during the pull, or on a size-4
    closer, doors stopped at 0.68-0.70 rad, and a margin of 0.04 started the episode again)."""
    pull_stall_margin: float = 0.12
    """A pull that stalls (``stall_time``) within this of ``pull_angle``, the base backed all the
    way, is done where it stopped: the hand-over takes the lever there. Farther short, the expert
    lets go and starts again (a new attempt costs about 10 s), rad."""
    wide_end_margin: float = 0.05
    """The swing is done within this of ``wide_angle``, rad."""
    swing_reach_error: float = 0.03
    """IK error of the swinging hand beyond which the right arm has run out of reach, m."""
    brace_press_error: float = 0.03
    """The brace presses the leaf once the left hand's IK error is below this, m."""
    recover_release_time: float = 1.0
    """Recovering, the hands back off for this long after letting go before they fold, s."""
    recover_shut_angle: float = 0.2
    """Recovering, the approach starts again once the door has swung this near shut, rad (the last
    part, the closer's latching zone, is slow)."""

    # -- the base while the door is swung and driven through
    swing_yaw_tol: float = 0.03
    """The base turns after the swinging door when its heading is this far off, rad."""
    swing_turn_share: float = 0.3
    """... at this share of the MPC's turn-rate limit."""
    pull_path_accel: float = 0.2
    """Acceleration of the base backing away during the pull, m/s^2."""
    drive_accel: float = 0.3
    """Acceleration of the drive through, m/s^2."""
    pull_table_points: int = 16
    """Door angles at which the handle's travel toward the robot is tabulated for the pull."""
    pull_path_points: int = 30
    """Points of the reversing arc the base follows during the pull."""
    drive_curve_points: int = 30
    """Points of the drive through's curve onto the doorway's line."""


@dataclass
class ExpertConfig:
    """Everything the expert needs beyond the scene."""

    base_mpc: BaseMPCConfig = field(default_factory=BaseMPCConfig)
    scheduler: SchedulerConfig = field(default_factory=SchedulerConfig)
    ik: IKConfig = field(default_factory=IKConfig)
    stages: StageConfig = field(default_factory=StageConfig)
