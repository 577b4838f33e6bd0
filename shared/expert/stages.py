"""The stage machine: what the expert does, stage by stage, and how it recovers.

World frame (``docs/robot-interface.md``): the wall's robot-side face is x = 0, the hinge on the
robot's left (y > 0), the lever handle on the right, the door opens toward the robot. Stages, in
order (``STAGES``):

- ``approach``: the base turns to face the door and drives to the grasp pose (backing up first so
  the right arm can unfold in joint space clear of the leaf); the right hand goes to a keypoint in
  front of the lever.
- ``reach``: the right hand moves onto its lever keypoint (the lever between its open pads).
- ``grasp``: the fingers close (closing on nothing is a missed grasp: recovery).
- ``turn_handle``: the hand turns the lever down about its pivot until the latch frees.
- ``pull_open``: the hand pulls the lever along the door's arc while the base reverses along an arc
  that turns it toward the leaf, backing away as far as the handle comes toward it.
- ``handover``: the left arm unfolds and takes the lever's outer end; the right hand lets go.
- ``push_open``: the right hand goes out round the free edge and pinches the leaf's edge; the left
  lets go and becomes a guard at the robot's side; the right hand swings the door wide while the
  base turns to keep the edge in front of it.
- ``hold_door``: the left hand reaches round the free edge and braces the leaf's back face; the
  right hand lets go and folds.
- ``drive_through``: the base lines up with the doorway and drives through; the left brace slides
  along the leaf, then the left arm rides along as a guard.
- ``clear``: past the wall, the arms fold and the base stops.
- ``recover``: let go, fold, wait for the door to shut, and start again from ``approach``.

Recovery: the stages that hold the door check it against what they expect. A grasp that slipped
(the hand far from its lever keypoint), a missed grasp or a door pushed shut (its angle well below
where the stage holds it, or latched again) sends the expert to ``recover``. A stage that cannot
finish (keypoints out of reach, a stage timeout) ends the episode as a failure ``"<stage>: <cause>"``,
as do more than ``max_recoveries`` recoveries. ``act`` never raises for any of these.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from doorpass.expert.base_mpc import BaseMPC
from doorpass.expert.base_paths import along_polyline, concatenate, turn_in_place
from doorpass.expert.config import BaseMPCConfig, ExpertConfig
from doorpass.expert.door_model import DoorModel
from doorpass.expert.geometry import wrap_angle, yaw_rotation
from doorpass.expert.ik import DualArmIK
from doorpass.expert.scheduler import TaskSpaceScheduler
from doorpass.layout import ACTION_NAMES, ARM_JOINTS, ARMS, PRIVILEGED_NAMES, STATE_NAMES, index
from doorpass.sim import names
from doorpass.sim.world import HOME_ARM_POSE

STAGES: tuple[str, ...] = (
    "approach",
    "reach",
    "grasp",
    "turn_handle",
    "pull_open",
    "handover",
    "push_open",
    "hold_door",
    "drive_through",
    "clear",
    "recover",
)
"""Stage names; ``Episode.stage`` indexes into this tuple."""

OPEN, CLOSED = 0.0, 1.0
FINGER_OUTER = 0.011
"""Distance from the TCP axis to a closed finger pad's outer face, m."""
LEVER_FREE_AXIS = np.array([1.0, 0.2, 1.0])
"""Orientation weights about the TCP's x, y, z while on the lever: loose about the closing axis y
(pads clamp the lever from above and below whatever the hand's heading)."""
PUSH_FREE_AXIS = np.array([1.0, 1.0, 0.0])
"""... while pushing the leaf: free about the approach axis z."""
EDGE_PINCH_AXES = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
"""TCP axes (columns x, y, z) in the leaf frame pinching the free edge: approach along the leaf
toward the hinge, pads closing across the leaf's thickness."""
BRACE_AXES = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""TCP axes in the leaf frame bracing the back face: approach straight down, closing axis along
the leaf's normal."""


class ExpertFailure(Exception):
    """The expert cannot go on; ``cause`` says why (reported, never raised out of ``act``)."""

    def __init__(self, cause: str) -> None:
        super().__init__(cause)
        self.cause = cause


@dataclass
class Observation:
    """What the expert reads each control step (privileged simulator state included)."""

    time: float
    base_pose: np.ndarray
    """(3,) world x, y (m), yaw (rad)."""
    base_speed: float
    """|forward speed|, m/s."""
    door_angle: float
    """Hinge angle, rad, 0 = shut."""
    handle_angle: float
    """Lever angle, rad, 0 = rest, negative = pressed."""
    latched: bool
    qpos: np.ndarray
    """(nq,) full simulator configuration (for the IK)."""
    tcp: dict[str, np.ndarray]
    """Arm -> (3,) measured world TCP position, m."""
    grippers: dict[str, float]
    """Arm -> measured finger closure, 0 = open, 1 = closed."""


class DoorExpert:
    """Drives a :class:`doorpass.sim.world.DoorWorld` through the door; one instance per world."""

    def __init__(self, world, config: ExpertConfig) -> None:
        self.world = world
        self.config = config
        self.dt = world.control_dt
        limits = world.config.actions
        mpc_config = BaseMPCConfig(**vars(config.base_mpc))
        mpc_config.max_speed = min(mpc_config.max_speed, limits.base_v[1], -limits.base_v[0])
        mpc_config.max_turn_rate = min(mpc_config.max_turn_rate, limits.base_omega[1], -limits.base_omega[0])
        self.mpc = BaseMPC(mpc_config, self.dt)
        self.scheduler = TaskSpaceScheduler(config.scheduler, self.dt)
        self.ik = DualArmIK(world.model, config.ik, self.dt)
        self.door = DoorModel(world.model)
        self._tcp_sites = {arm: world.model.site(names.tcp_site(arm)).id for arm in ARMS}
        self._state_gripper = {arm: index(STATE_NAMES, f"{arm}_gripper") for arm in ARMS}

    # ------------------------------------------------------------------ episode
    def reset(self) -> None:
        """Start an episode from the world's current (just reset) state."""
        obs = self.observe()
        self.home_posture = {arm: np.array(HOME_ARM_POSE[arm], float) for arm in ARMS}
        self.ik.reset(obs.qpos)
        self.ik.configuration.update(obs.qpos)
        poses = {arm: self.ik.tcp_pose(arm) for arm in ARMS}
        self.home_tcp = {  # folded pose of each hand in the base frame
            arm: (
                yaw_rotation(obs.base_pose[2]).T @ (poses[arm][0] - np.r_[obs.base_pose[:2], 0.0]),
                yaw_rotation(obs.base_pose[2]).T @ poses[arm][1],
            )
            for arm in ARMS
        }
        self.scheduler.reset(poses, self.config.stages.lift, obs.grippers)
        self.mpc.reset()
        self.weights = {arm: np.ones(3) for arm in ARMS}
        self.joint_space: set[str] = set()
        self.ik_arms = {arm: obs.qpos[self.ik._arm_qpos[arm]].copy() for arm in ARMS}
        self.ik_error = {arm: 0.0 for arm in ARMS}
        self.posture = dict(self.home_posture)
        self.stage = ""
        self.timeline: list[tuple[str, int]] = []
        self.failure: str | None = None
        self.recoveries = 0
        self.recovery_causes: list[str] = []
        self.step_count = 0
        self.done = False
        self.ik_failures = 0
        self._enter("approach", obs)

    def observe(self) -> Observation:
        world = self.world
        privileged = world.privileged()
        state = world.state()
        data = world.data
        return Observation(
            time=world.time,
            base_pose=privileged[[index(PRIVILEGED_NAMES, n) for n in ("base_x", "base_y", "base_yaw")]].astype(float),
            base_speed=abs(float(state[index(STATE_NAMES, "base_v")])),
            door_angle=float(privileged[index(PRIVILEGED_NAMES, "door_angle")]),
            handle_angle=float(privileged[index(PRIVILEGED_NAMES, "handle_angle")]),
            latched=bool(privileged[index(PRIVILEGED_NAMES, "latched")] > 0.5),
            qpos=data.qpos.copy(),
            tcp={arm: data.site_xpos[self._tcp_sites[arm]].copy() for arm in ARMS},
            grippers={arm: float(state[self._state_gripper[arm]]) for arm in ARMS},
        )

    def act(self) -> np.ndarray:
        """The action (17,) for this control step, in ``ACTION_NAMES`` order."""
        started = time.perf_counter()
        obs = self.observe()
        if not self.done and self.failure is None:
            try:
                if self.stage_steps * self.dt > self.config.stages.stage_timeout:
                    raise ExpertFailure("timed out")
                next_stage = getattr(self, f"_{self.stage}")(obs)
                if next_stage is not None:
                    self._enter(next_stage, obs)
            except ExpertFailure as failure:
                self.failure = f"{self.stage}: {failure.cause}"
        decided = time.perf_counter()
        self.stage_steps += 1
        self.step_count += 1
        action = self._command(obs)
        self.timing["stages"] = decided - started
        return action

    @property
    def stage_index(self) -> int:
        return STAGES.index(self.stage)

    # ------------------------------------------------------------------ helpers
    def _enter(self, stage: str, obs: Observation) -> None:
        self.stage = stage
        self.stage_steps = 0
        self.phase = 0  # a stage's steps are numbered 0, 1, 2, ... in the order they happen
        self.timeline.append((stage, self.step_count))
        enter = getattr(self, f"_enter_{stage}", None)
        if enter is not None:
            enter(obs)

    def _command(self, obs: Observation) -> np.ndarray:
        started = time.perf_counter()
        self.scheduler.step()
        pose = obs.base_pose
        targets = {arm: self.scheduler.world_pose(arm, pose) for arm in ARMS}
        scheduled = time.perf_counter()
        result = self.ik.solve(
            obs.qpos, targets, self.posture, self.scheduler.lift.value, self.weights, frozenset(self.joint_space)
        )
        solved = time.perf_counter()
        if not result.solved:
            self.ik_failures += 1
        for arm in self.joint_space:  # the task-space target waits where the joint move has the hand
            self.scheduler.place(arm, *self.ik.tcp_pose(arm))
        self.ik_arms = result.arms
        self.ik_error = result.position_error
        base = self.mpc.step(pose)
        # seconds each part of this control step's planning took (bench/bench_expert.py)
        self.timing = {"scheduler": scheduled - started, "ik": solved - scheduled, "mpc": time.perf_counter() - solved}
        action = np.zeros(len(ACTION_NAMES))
        if not self.done and self.failure is None:
            action[index(ACTION_NAMES, "base_v")] = base.v
            action[index(ACTION_NAMES, "base_omega")] = base.omega
        action[index(ACTION_NAMES, "lift")] = result.lift
        for arm in ARMS:
            start = index(ACTION_NAMES, f"{arm}_arm_j1")
            action[start : start + ARM_JOINTS] = result.arms[arm]
            action[index(ACTION_NAMES, f"{arm}_gripper")] = self.scheduler.grippers[arm].value
        return action

    def _keyframe(self, arm: str, pose: tuple[np.ndarray, np.ndarray], obs: Observation, frame: str = "world", speed: float = 1.0) -> None:
        self.scheduler.set_keyframe(arm, pose[0], pose[1], obs.base_pose, frame=frame, speed_scale=speed)

    def _joint_move(self, arm: str, joints) -> None:
        """Move ``arm`` in joint space to ``joints`` (6,) rad (unfold, fold)."""
        self.joint_space.add(arm)
        self.posture[arm] = np.asarray(joints, float)

    def _joint_move_done(self, arm: str, tol: float = 0.03) -> bool:
        return float(np.max(np.abs(self.ik_arms[arm] - self.posture[arm]))) < tol

    def _task_space(self, arm: str) -> None:
        """Back to task space from where the joint move left the hand."""
        self.joint_space.discard(arm)

    def _stow(self, arm: str) -> None:
        """Fold ``arm`` back to its home pose."""
        self.weights[arm] = np.ones(3)
        self._joint_move(arm, self.home_posture[arm])

    def _lever(self, arm: str, door_angle: float, handle_angle: float, standoff: float = 0.0):
        s = self.config.stages
        along = s.right_lever_along if arm == "right" else s.left_lever_along
        return self.door.lever_keypoint(along, door_angle, handle_angle, standoff - s.grasp_depth)

    def _reached(self, arm: str, obs: Observation, tol: float = 0.01) -> bool:
        """The scheduled target is at its keyframe and the measured TCP on the target."""
        target, _ = self.scheduler.world_pose(arm, obs.base_pose)
        return self.scheduler.arrived(arm) and float(np.linalg.norm(obs.tcp[arm] - target)) < tol

    def _drive(self, obs: Observation, goal_xy: tuple[float, float], final_yaw: float | None, speed: float) -> None:
        """Base path from where it is to ``goal_xy``: turn toward it, drive, turn to ``final_yaw``."""
        c = self.config.base_mpc
        pose = obs.base_pose
        delta = np.asarray(goal_xy) - pose[:2]
        distance = float(np.linalg.norm(delta))
        parts = []
        if distance > 0.02:
            heading = float(np.arctan2(delta[1], delta[0]))
            reverse = abs(wrap_angle(heading - pose[2])) > np.pi / 2
            facing = heading + np.pi if reverse else heading
            parts.append(turn_in_place(pose, facing, 0.6 * c.max_turn_rate, c.max_turn_accel, self.dt))
            parts.append(along_polyline(np.array([pose[:2], goal_xy]), speed, c.max_accel * 0.5, self.dt, reverse=reverse))
            end = np.array([goal_xy[0], goal_xy[1], facing])
        else:
            end = pose.copy()
        if final_yaw is not None:
            parts.append(turn_in_place(end, final_yaw, 0.6 * c.max_turn_rate, c.max_turn_accel, self.dt))
        if parts:
            self.mpc.follow(concatenate(parts))

    def _base_arrived(self, obs: Observation, tol: float = 0.03) -> bool:
        path = self.mpc.path
        if path is None or self.mpc.remaining_steps() > 0:
            return False
        goal = path.goal
        return (
            float(np.linalg.norm(obs.base_pose[:2] - goal[:2])) < tol
            and abs(float(wrap_angle(obs.base_pose[2] - goal[2]))) < 0.05
            and obs.base_speed < 0.03
        )

    def _start_recovery(self, cause: str) -> str:
        self.recoveries += 1
        self.recovery_causes.append(f"{self.stage}: {cause}")
        if self.recoveries > self.config.stages.max_recoveries:
            raise ExpertFailure(f"gave up after {self.recoveries - 1} recoveries ({cause})")
        return "recover"

    # ------------------------------------------------------------------ stages
    def _enter_approach(self, obs: Observation) -> None:
        s = self.config.stages
        self.scheduler.set_lift(s.lift)
        if "right" in self.joint_space and self._joint_move_done("right", tol=0.05):
            # after a recovery the right arm is already unfolded: straight to the grasp pose
            self.phase = 1
            self._drive(obs, (s.grasp_base_x, s.grasp_base_y), 0.0, s.approach_speed)
            return
        self._drive(obs, (s.grasp_base_x - s.unfold_clearance, s.grasp_base_y), 0.0, s.approach_speed)

    def _approach(self, obs: Observation) -> str | None:
        s = self.config.stages
        # the arm unfolds once the base faces the door: unfolding sweeps the hand wide
        if self.phase == 0 and self._base_arrived(obs):
            self._joint_move("right", s.right_ready)
            self.phase = 1
        if self.phase == 1 and self._joint_move_done("right"):
            self._task_space("right")
            self.weights["right"] = LEVER_FREE_AXIS
            self.posture["right"] = np.asarray(s.right_ready, float)
            if self.mpc.path is None or self._base_arrived(obs):
                self._drive(obs, (s.grasp_base_x, s.grasp_base_y), 0.0, s.creep_speed)
            self.phase = 2
        if self.phase == 2:
            self._keyframe("right", self._lever("right", 0.0, 0.0, s.pregrasp_standoff), obs)
            if self._base_arrived(obs) and self.scheduler.arrived("right"):
                return "reach"
        return None

    def _enter_reach(self, obs: Observation) -> None:
        self._keyframe("right", self._lever("right", 0.0, 0.0), obs, speed=0.4)

    def _reach(self, obs: Observation) -> str | None:
        if self._reached("right", obs, tol=0.012):
            return "grasp"
        if self.scheduler.arrived("right") and self.stage_steps * self.dt > 4.0:
            off = float(np.linalg.norm(obs.tcp["right"] - self.scheduler.world_pose("right", obs.base_pose)[0]))
            raise ExpertFailure(f"handle out of reach (hand {off * 100:.1f} cm off the lever)")
        return None

    def _enter_grasp(self, obs: Observation) -> None:
        self.scheduler.set_gripper("right", CLOSED)

    def _grasp(self, obs: Observation) -> str | None:
        if self.stage_steps * self.dt < self.config.stages.grip_settle:
            return None
        if obs.grippers["right"] > 0.97:  # closed on nothing
            return self._start_recovery("missed the lever")
        return "turn_handle"

    def _enter_turn_handle(self, obs: Observation) -> None:
        self._keyframe("right", self._lever("right", 0.0, self.config.stages.handle_press), obs, speed=0.3)

    def _turn_handle(self, obs: Observation) -> str | None:
        if self._slipped("right", obs):
            return self._start_recovery("grasp slipped while turning the handle")
        if not obs.latched and obs.handle_angle < -0.5:
            return "pull_open"
        if self.scheduler.arrived("right") and self.stage_steps * self.dt > 4.0:
            return self._start_recovery("handle did not turn")
        return None

    def _slipped(self, arm: str, obs: Observation) -> bool:
        """The TCP is off its lever keypoint (at the measured door and handle angles)."""
        keypoint, _ = self._lever(arm, obs.door_angle, obs.handle_angle)
        return float(np.linalg.norm(obs.tcp[arm] - keypoint)) > self.config.stages.slip_distance

    def _enter_pull_open(self, obs: Observation) -> None:
        """The base backs away as far as the handle comes toward it, so the arm keeps its reach."""
        s = self.config.stages
        angles = np.linspace(0.0, s.pull_angle, 16)
        handle_x = np.array([self._lever("right", a, s.handle_press)[0][0] for a in angles])
        self.pull_backing = (handle_x[0] - handle_x) * s.pull_backing
        self.pull_angles = angles
        self.pull_start = obs.base_pose.copy()
        self.pull_best, self.pull_best_step = obs.door_angle, 0
        self._joint_move("left", s.left_guard)  # the folded left hand would meet the opening leaf
        # reverse along an arc that turns the base toward the opening leaf (yaw falls to
        # pull_turn): the handle then stays in front of the right shoulder
        distance = np.linspace(0.0, self.pull_backing[-1], 30)
        yaw = obs.base_pose[2] + s.pull_turn * distance / distance[-1]
        step = np.diff(distance, prepend=0.0)
        x = obs.base_pose[0] - np.cumsum(np.cos(yaw) * step)
        y = obs.base_pose[1] - np.cumsum(np.sin(yaw) * step)
        self.mpc.follow(along_polyline(np.stack([x, y], 1), s.pull_speed, 0.2, self.dt, reverse=True))

    def _pull_open(self, obs: Observation) -> str | None:
        s = self.config.stages
        if self._slipped("right", obs):
            return self._start_recovery("grasp slipped while pulling")
        if obs.latched:
            return self._start_recovery("door shut again while pulling")
        if obs.door_angle > self.pull_best + 0.01:
            self.pull_best, self.pull_best_step = obs.door_angle, self.stage_steps
        elif (self.stage_steps - self.pull_best_step) * self.dt > s.stall_time:
            return self._start_recovery("door stopped following the pull")
        backed = float(np.linalg.norm(obs.base_pose[:2] - self.pull_start[:2]))
        matching = float(np.interp(backed, self.pull_backing, self.pull_angles))
        commanded = min(matching + 0.5 * s.pull_lead, obs.door_angle + s.pull_lead, s.pull_angle)
        self._keyframe("right", self._lever("right", commanded, s.handle_press), obs, speed=0.6)
        if obs.door_angle >= s.pull_angle - 0.04 and self._base_arrived(obs, tol=0.05):
            return "handover"
        return None

    def _enter_handover(self, obs: Observation) -> None:
        self.hold_angle = self.config.stages.pull_angle
        self.weights["left"] = LEVER_FREE_AXIS

    def _handover(self, obs: Observation) -> str | None:
        s = self.config.stages
        angle = self.hold_angle
        if obs.door_angle < angle - s.door_lost_margin:
            return self._start_recovery("door pushed shut during the hand-over")
        self._keyframe("right", self._lever("right", angle, s.handle_press), obs, speed=0.6)
        if self.phase == 0:  # right holds the door; left folds in, unfolds toward the lever
            self._joint_move("left", self.home_posture["left"])
            self.phase = 1
        elif self.phase == 1 and self._joint_move_done("left", tol=0.05):
            self._joint_move("left", s.left_ready)
            self.phase = 2
        elif self.phase == 2 and self._joint_move_done("left"):
            self._task_space("left")
            self.phase = 3
        elif self.phase == 3:
            self._keyframe("left", self._lever("left", obs.door_angle, obs.handle_angle, s.pregrasp_standoff), obs)
            if self.scheduler.arrived("left"):
                self.phase = 4
        elif self.phase == 4:
            self._keyframe("left", self._lever("left", obs.door_angle, obs.handle_angle), obs, speed=0.4)
            if self._reached("left", obs, tol=0.012):
                self.scheduler.set_gripper("left", CLOSED)
                self.phase, self.phase_start = 5, self.stage_steps
        elif self.phase == 5:
            if (self.stage_steps - self.phase_start) * self.dt > s.grip_settle:
                if obs.grippers["left"] > 0.97:
                    return self._start_recovery("left hand missed the lever")
                self.scheduler.set_gripper("right", OPEN)
                self.phase, self.phase_start = 6, self.stage_steps
        elif self.phase == 6:
            if self.scheduler.grippers_arrived() and (self.stage_steps - self.phase_start) * self.dt > s.release_settle:
                return "push_open"
        return None

    def _edge_keypoint(self, door_angle: float, outside: float):
        """Right hand pinching the leaf's free edge below the handle; ``outside`` m off the edge.

        The TCP approaches along the leaf toward the hinge, its pads closing across the leaf.
        """
        s = self.config.stages
        local = np.array([-0.5 * self.door.leaf_thickness, self.door.leaf_edge_y + s.pinch_depth - outside, s.pinch_height])
        position, leaf = self.door.leaf_point(local, door_angle)
        return position, leaf @ EDGE_PINCH_AXES

    def _enter_push_open(self, obs: Observation) -> None:
        self.weights["right"] = LEVER_FREE_AXIS  # loose about the closing axis (the leaf normal)

    def _push_open(self, obs: Observation) -> str | None:
        """Right hand off the lever and onto the leaf's edge; left lets go; swing the door wide."""
        s = self.config.stages
        if self.phase == 0:  # back out of the lever
            self._keyframe("right", self._lever("right", self.hold_angle, s.handle_press, 0.12), obs)
            if self.scheduler.arrived("right"):
                self.phase = 1
        elif self.phase == 1:  # clear of the leaf's front face, out beyond the free edge
            position, rotation = self._edge_keypoint(obs.door_angle, s.edge_clearance)
            self._keyframe("right", (position - s.edge_clearance * rotation[:, 1], rotation), obs)
            if self.scheduler.arrived("right"):
                self.phase = 2
        elif self.phase == 2:  # in line with the leaf, off its edge
            self._keyframe("right", self._edge_keypoint(obs.door_angle, s.edge_clearance), obs)
            if self.scheduler.arrived("right"):
                self.phase = 3
        elif self.phase == 3:  # slide the pads over the edge and pinch
            self._keyframe("right", self._edge_keypoint(obs.door_angle, 0.0), obs, speed=0.4)
            if self._reached("right", obs, tol=0.025):  # the open pads leave 2 cm either side
                self.scheduler.set_gripper("right", CLOSED)
                self.phase, self.phase_start = 4, self.stage_steps
        elif self.phase == 4:
            if (self.stage_steps - self.phase_start) * self.dt > s.grip_settle:
                self.scheduler.set_gripper("left", OPEN)
                self.phase, self.phase_start = 5, self.stage_steps
        elif self.phase == 5:
            if (self.stage_steps - self.phase_start) * self.dt > s.release_settle:
                self._keyframe("left", self._lever("left", obs.door_angle, obs.handle_angle, 0.12), obs)
                self.phase = 6
        elif self.phase == 6:
            if self.scheduler.arrived("left"):
                self._joint_move("left", s.left_guard)
                self.phase = 7
        elif self.phase == 7:  # swing the door wide by its edge while the base turns to follow it
            commanded = min(obs.door_angle + s.pull_lead, s.wide_angle)
            self._keyframe("right", self._edge_keypoint(commanded, 0.0), obs, speed=0.5)
            if self.mpc.path is None or self.mpc.remaining_steps() == 0:
                progress = (commanded - self.hold_angle) / max(s.wide_angle - self.hold_angle, 1e-6)
                yaw = self.pull_start[2] + s.pull_turn + progress * (s.swing_yaw - s.pull_turn)
                if abs(float(wrap_angle(yaw - obs.base_pose[2]))) > 0.03:
                    c = self.config.base_mpc
                    self.mpc.follow(turn_in_place(obs.base_pose, yaw, 0.3 * c.max_turn_rate, c.max_turn_accel, self.dt))
            out_of_reach = self.ik_error["right"] > 0.03 and obs.door_angle >= s.min_wide_angle
            if obs.door_angle >= s.wide_angle - 0.05 or out_of_reach:
                return "hold_door"
        if obs.door_angle < self.hold_angle - s.door_lost_margin:
            return self._start_recovery("door pushed shut while swinging it open")
        return None

    def _brace_keypoint(self, door_angle: float, behind: float):
        """Left hand hanging down behind the leaf near its free edge, a closed finger's outer face on
        the back face; ``behind`` m between that face and the leaf (negative: pressed into it)."""
        s = self.config.stages
        local = np.array([FINGER_OUTER + behind, self.door.leaf_edge_y + s.brace_from_edge, s.brace_height])
        position, leaf = self.door.leaf_point(local, door_angle)
        return position, leaf @ BRACE_AXES

    def _anchor_along_leaf(self, obs: Observation) -> tuple[float, np.ndarray]:
        """Leaf-frame y (m, negative toward the free edge) of the base-frame ``brace_anchor``, and the
        leaf's rotation (3, 3)."""
        anchor_xy = self.config.stages.brace_anchor
        anchor = yaw_rotation(obs.base_pose[2]) @ np.array([*anchor_xy, 0.0]) + np.r_[obs.base_pose[:2], 0.0]
        origin, leaf = self.door.leaf_point(np.zeros(3), obs.door_angle)
        return float((leaf.T @ (anchor - origin))[1]), leaf

    def _sliding_brace(self, obs: Observation):
        """The brace slid along the back face to the point beside the robot's left hand anchor."""
        s = self.config.stages
        along, leaf = self._anchor_along_leaf(obs)
        along = float(np.clip(along, self.door.leaf_edge_y + 0.06, -s.brace_release_from_hinge))
        local = np.array([FINGER_OUTER - s.brace_press, along, s.brace_height])
        position, _ = self.door.leaf_point(local, obs.door_angle)
        return position, leaf @ BRACE_AXES

    def _enter_hold_door(self, obs: Observation) -> None:
        self._task_space("left")
        self.weights["left"] = PUSH_FREE_AXIS
        self.brace_angle = obs.door_angle

    def _hold_door(self, obs: Observation) -> str | None:
        """The left hand goes round the free edge and braces the leaf from behind; the right lets go."""
        s = self.config.stages
        if self.phase == 0:  # beyond the free edge, behind the leaf's plane
            self.scheduler.set_gripper("left", CLOSED)
            self._keyframe("left", self._brace_keypoint(self.brace_angle, s.edge_clearance), obs)
            if self._reached("left", obs, tol=0.03):
                self.phase = 1
        elif self.phase == 1:  # a closed finger onto the back face, pressing
            self._keyframe("left", self._brace_keypoint(self.brace_angle, -s.brace_press), obs, speed=0.4)
            if self.scheduler.arrived("left") and self.ik_error["left"] < 0.03:
                self.scheduler.set_gripper("right", OPEN)
                self.phase, self.phase_start = 2, self.stage_steps
        elif self.phase == 2 and (self.stage_steps - self.phase_start) * self.dt > s.release_settle:
            position, rotation = self.scheduler.world_pose("right", obs.base_pose)
            self._keyframe("right", (position - 0.06 * rotation[:, 2], rotation), obs)
            self.phase = 3
        elif self.phase == 3 and self.scheduler.arrived("right"):
            self._stow("right")
            return "drive_through"
        if obs.door_angle < s.min_wide_angle - s.door_lost_margin:
            return self._start_recovery("door pushed shut while bracing it")
        return None

    def _enter_drive_through(self, obs: Observation) -> None:
        """Forward along a gentle curve to the doorway's line, then straight through: no turn on
        the spot, which would swing the bracing hand off the leaf."""
        s = self.config.stages
        pose = obs.base_pose
        ahead = pose[:2] + s.drive_lead_in * np.array([np.cos(pose[2]), np.sin(pose[2])])
        points = np.array([pose[:2], ahead, [ahead[0] + s.drive_lead_in, s.doorway_y], [s.exit_base_x, s.doorway_y]])
        self.mpc.follow(along_polyline(points, s.drive_speed, 0.3, self.dt))

    def _drive_through(self, obs: Observation) -> str | None:
        """The left hand's brace slides along the leaf while it can; then the arm folds and the leaf
        leans on the robot's side as it passes."""
        s = self.config.stages
        if self.phase == 0:
            brace = self._sliding_brace(obs)
            self._keyframe("left", brace, obs)
            if self.ik_error["left"] > s.brace_lost or self._brace_at_hinge(obs):
                # off the leaf, toward the robot, riding along; folding here would sweep into it
                position, rotation = self.scheduler.world_pose("left", obs.base_pose)
                inward = yaw_rotation(obs.base_pose[2]) @ np.array([0.0, -s.brace_retreat, 0.0])
                self._keyframe("left", (position + inward, rotation), obs, frame="base")
                self.phase = 1
        if self.world.base_through_doorway():
            self._stow("left")
            return "clear"
        in_front = obs.base_pose[0] < s.committed_x  # past it, a closing door only meets its back
        if in_front and (obs.latched or obs.door_angle < s.shut_while_driving):
            return self._start_recovery("door closed in front of the robot")
        return None

    def _brace_at_hinge(self, obs: Observation) -> bool:
        along, _ = self._anchor_along_leaf(obs)
        return along > -self.config.stages.brace_release_from_hinge

    def _clear(self, obs: Observation) -> str | None:
        if self._base_arrived(obs, tol=0.08) and self.scheduler.arrived("left"):
            self.done = True
        return None

    def _enter_recover(self, obs: Observation) -> None:
        for arm in ARMS:
            self.scheduler.set_gripper(arm, OPEN)
        self.phase_start = self.stage_steps

    def _recover(self, obs: Observation) -> str | None:
        """Let go, back the hands off, fold them, and wait for the door to shut and latch."""
        if self.phase == 0:
            for arm in ARMS:
                position, rotation = self.scheduler.world_pose(arm, obs.base_pose)
                self._keyframe(arm, (position - 0.10 * rotation[:, 2], rotation), obs)
            self.phase = 1
        elif self.phase == 1 and self.stage_steps * self.dt > 1.0:
            # the left arm folds; the right goes straight back to its reaching posture
            self._stow("left")
            self.weights["right"] = np.ones(3)
            self._joint_move("right", self.config.stages.right_ready)
            self.mpc.stop()
            self.phase = 2
        elif self.phase == 2 and obs.latched and all(self.scheduler.arrived(a) for a in ARMS):
            return "approach"
        return None
