"""The stage machine: what the expert does, stage by stage, and how it recovers.

World frame (``docs/robot-interface.md``): the wall's robot-side face is x = 0, the hinge on the
robot's left (y > 0), the lever handle on the right, the door opens toward the robot. A door hinged
on the right is planned as its left-hinged mirror image (:mod:`doorpass.expert.stages.mirror`), so
the roles below swap arms there. Stages, in order (``STAGES``):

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
  right hand lets go, steps off the leaf and folds.
- ``drive_through``: the left hand pushes the leaf a little wider; the base lines up with the
  doorway and drives through, the brace holding the leaf until it is out of reach, then the left
  arm rides along as a guard.
- ``clear``: past the wall, the arms fold and the base stops.
- ``recover``: let go, fold, wait for the door to swing shut, and start again from ``approach``.

Recovery: the stages that hold the door check it against what they expect. A grasp that slipped
(the hand far from its lever keypoint), a missed grasp or a door pushed shut (its angle well below
where the stage holds it, or latched again) sends the expert to ``recover``. A stage that cannot
finish (keypoints out of reach, a stage timeout) ends the episode as a failure ``"<stage>: <cause>"``,
as do more than ``max_recoveries`` recoveries. ``act`` never raises for any of these.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from doorpass.expert.config import ExpertConfig
from doorpass.expert.door_fit import fit_to_door
from doorpass.expert.door_model import DoorModel
from doorpass.expert.stages.approach import Approach
from doorpass.expert.stages.base import ExpertFailure, NeedsRecovery, Outcome, Stage, StageContext
from doorpass.expert.stages.drive_through import Clear, DriveThrough
from doorpass.expert.stages.handle import Grasp, Reach, TurnHandle
from doorpass.expert.stages.handover import Handover
from doorpass.expert.stages.hold_door import HoldDoor
from doorpass.expert.stages.keypoints import DoorKeypoints
from doorpass.expert.stages.mirror import DoorMirror
from doorpass.expert.stages.motion import RobotMotion
from doorpass.expert.stages.observation import Observation
from doorpass.expert.stages.pull_open import PullOpen
from doorpass.expert.stages.push_open import PushOpen
from doorpass.expert.stages.recover import Recover
from doorpass.layout import ACTION_NAMES, ARM_JOINTS, ARMS, PRIVILEGED_NAMES, STATE_NAMES, index
from doorpass.sim import names

TRANSITIONS: tuple[tuple[type[Stage], type[Stage] | None], ...] = (
    # stage         the next one when it has finished
    (Approach, Reach),
    (Reach, Grasp),
    (Grasp, TurnHandle),
    (TurnHandle, PullOpen),
    (PullOpen, Handover),
    (Handover, PushOpen),
    (PushOpen, HoldDoor),
    (HoldDoor, DriveThrough),
    (DriveThrough, Clear),
    (Clear, None),  # the episode is done
    (Recover, Approach),
)
"""Every stage's successor; any stage may instead ask for ``recover`` (:class:`NeedsRecovery`) or
fail the episode (:class:`ExpertFailure`)."""

STAGES: tuple[str, ...] = tuple(stage.name for stage, _ in TRANSITIONS)
"""Stage names; ``Episode.stage`` indexes into this tuple."""

RECOVERY_STAGE = Recover.name


class DoorExpert:
    """Drives a :class:`doorpass.sim.world.DoorWorld` through the door; make one per episode, after
    the world's reset (it fits its stage settings to the door then in the world:
    :mod:`doorpass.expert.door_fit`, and plans a right-hinged door in its mirror)."""

    def __init__(self, world, config: ExpertConfig) -> None:
        self.world = world
        self.mirror = DoorMirror(world) if world.geometry.hinge_side == "right" else None
        """The left-hinged twin the expert plans in, for a right-hinged door (else None)."""
        twin = world if self.mirror is None else self.mirror
        geometry, model = twin.geometry, twin.model
        self.config = config = fit_to_door(config, geometry)
        self.dt = world.control_dt
        self.motion = RobotMotion(model, world.config.actions, self.dt, config, world.command_delay)
        keypoints = DoorKeypoints(DoorModel(model), config.stages)
        context = StageContext(self.motion, keypoints, config.stages, world.config.door)
        self.stages: dict[str, Stage] = {stage.name: stage(context) for stage, _ in TRANSITIONS}
        self.next_stage = {stage.name: None if after is None else after.name for stage, after in TRANSITIONS}
        self._tcp_sites = {arm: world.model.site(names.tcp_site(arm)).id for arm in ARMS}
        self._state_gripper = {arm: index(STATE_NAMES, f"{arm}_gripper") for arm in ARMS}
        self._base_pose = [index(PRIVILEGED_NAMES, n) for n in ("base_x", "base_y", "base_yaw")]
        # the episode's record (``reset`` starts it; the rollout reads it)
        self.stage = STAGES[0]
        """Name of the current stage."""
        self.timeline: list[tuple[str, int]] = []
        """(stage, first control step) of every stage entered, in order."""
        self.failure: str | None = None
        """``"<stage>: <cause>"`` once the expert has given up."""
        self.done = False
        """True once ``clear`` has finished: the robot is through."""
        self.recoveries = 0
        self.recovery_causes: list[str] = []
        """``"<stage>: <cause>"`` of every recovery."""
        self.step_count = 0
        self.ik_failures = 0
        """Control steps whose IK found no solution (the arms then held)."""
        self.timing: dict[str, float] = {}
        """Seconds each part of the last control step's planning took (``bench/bench_expert.py``)."""

    # ------------------------------------------------------------------ episode
    def reset(self) -> None:
        """Start an episode from the world's current (just reset) state."""
        obs = self.observe()
        self.motion.reset(obs)
        self.timeline = []
        self.failure = None
        self.recoveries = 0
        self.recovery_causes = []
        self.step_count = 0
        self.done = False
        self.ik_failures = 0
        self._enter(STAGES[0], obs)

    def observe(self) -> Observation:
        """This step's reading, of the left-hinged twin where the door is hinged on the right."""
        world = self.world
        privileged = world.privileged()
        state = world.state()
        data = world.data
        obs = Observation(
            time=world.time,
            base_pose=privileged[self._base_pose].astype(float),
            base_speed=abs(float(state[index(STATE_NAMES, "base_v")])),
            door_angle=float(privileged[index(PRIVILEGED_NAMES, "door_angle")]),
            handle_angle=float(privileged[index(PRIVILEGED_NAMES, "handle_angle")]),
            latched=bool(privileged[index(PRIVILEGED_NAMES, "latched")] > 0.5),
            through_doorway=world.base_through_doorway(),
            qpos=data.qpos.copy(),
            tcp={arm: data.site_xpos[self._tcp_sites[arm]].copy() for arm in ARMS},
            grippers={arm: float(state[self._state_gripper[arm]]) for arm in ARMS},
        )
        return obs if self.mirror is None else self.mirror.observation(obs)

    def act(self) -> np.ndarray:
        """The action (17,) for this control step, in ``ACTION_NAMES`` order."""
        started = time.perf_counter()
        obs = self.observe()
        if self.motion.mpc.command_delay:  # plan for the moment the command runs
            obs = dataclasses.replace(obs, base_pose=self.motion.mpc.predicted(obs.base_pose))
        if not self.done and self.failure is None:
            try:
                self._advance(obs)
            except ExpertFailure as failure:
                self.failure = f"{self.stage}: {failure.cause}"
        decided = time.perf_counter()
        self.stages[self.stage].steps += 1
        self.step_count += 1
        action = self._command(obs)
        self.timing["stages"] = decided - started
        return action if self.mirror is None else self.mirror.action(action)

    @property
    def stage_index(self) -> int:
        return STAGES.index(self.stage)

    # ------------------------------------------------------------------ the machine
    def _advance(self, obs: Observation) -> None:
        """One step of the current stage, and the transition its outcome asks for."""
        stage = self.stages[self.stage]
        if stage.seconds() > self.config.stages.stage_timeout:
            raise ExpertFailure("timed out")
        outcome: Outcome | None = stage.step(obs)
        if isinstance(outcome, NeedsRecovery):
            self.recoveries += 1
            self.recovery_causes.append(f"{self.stage}: {outcome.cause}")
            if self.recoveries > self.config.stages.max_recoveries:
                raise ExpertFailure(f"gave up after {self.recoveries - 1} recoveries ({outcome.cause})")
            self._enter(RECOVERY_STAGE, obs)
        elif outcome is not None:
            following = self.next_stage[self.stage]
            if following is None:
                self.done = True
            else:
                self._enter(following, obs)

    def _enter(self, name: str, obs: Observation) -> None:
        self.stage = name
        stage = self.stages[name]
        stage.steps = 0
        self.timeline.append((name, self.step_count))
        stage.enter(obs)

    def _command(self, obs: Observation) -> np.ndarray:
        """What the stages asked for, as an action: scheduler, IK, MPC (the base stands still once
        the episode is over)."""
        motion = self.motion
        started = time.perf_counter()
        motion.scheduler.step()
        pose = obs.base_pose
        targets = {arm: motion.scheduler.world_pose(arm, pose) for arm in ARMS}
        scheduled = time.perf_counter()
        result = motion.ik.solve(
            obs.qpos, targets, motion.posture, motion.scheduler.lift.value, motion.weights, frozenset(motion.joint_space)
        )
        solved = time.perf_counter()
        if not result.solved:
            self.ik_failures += 1
        motion.take_ik(result)
        base = motion.mpc.step(pose)
        self.timing = {"scheduler": scheduled - started, "ik": solved - scheduled, "mpc": time.perf_counter() - solved}
        action = np.zeros(len(ACTION_NAMES))
        if not self.done and self.failure is None:
            action[index(ACTION_NAMES, "base_v")] = base.v
            action[index(ACTION_NAMES, "base_omega")] = base.omega
        action[index(ACTION_NAMES, "lift")] = result.lift
        for arm in ARMS:
            start = index(ACTION_NAMES, f"{arm}_arm_j1")
            action[start : start + ARM_JOINTS] = result.arms[arm]
            action[index(ACTION_NAMES, f"{arm}_gripper")] = motion.scheduler.grippers[arm].value
        return action
