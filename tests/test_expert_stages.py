"""The expert's stage machine and rollout in the real simulated world (cameras off unless asked)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from doorpass.expert.config import ExpertConfig
from doorpass.expert.rollout import EpisodeRunner, run_episode
from doorpass.expert.stages import STAGES, DoorExpert
from doorpass.layout import CAMERAS, PRIVILEGED_NAMES, index
from doorpass.seeding import TUNING_SEEDS, scene_seed
from doorpass.sim.config import load_sim_config
from doorpass.sim.scene import draw_scene
from doorpass.sim.world import DoorWorld, home_arm_pose

NOMINAL_SEED = 777
"""Collection seed of the nominal episodes here, one the expert was never tuned on."""
DISTURBANCE_SEED = 999
"""... of the disturbance episodes (episode 0: pushed shut while pulled open, at 10.6 s)."""
HARD_PUSH = "disturbance.force=[160, 200]"
"""A push the grasp cannot hold against: the scenario's own 40-80 N no longer tears the lever out
of the pads (episodes 0-3 of ``DISTURBANCE_SEED`` hold on through it)."""


def stage_names(episode) -> list[str]:
    return [stage for stage, _ in episode.meta.stage_timeline]


def one_episode(preset: str, scenario: str, seed: int, index: int, overrides=(), config: ExpertConfig | None = None):
    """Episode ``index`` of collection ``seed`` on a world of its own (closed after), cameras off."""
    runner = EpisodeRunner(load_sim_config(preset, list(overrides)), config)
    try:
        return runner.run(preset, scenario, seed, index, render=False)
    finally:
        runner.close()


@pytest.fixture(scope="module")
def runner() -> EpisodeRunner:
    runner = EpisodeRunner(load_sim_config("paper", ["episode.time_limit=30"]))
    yield runner
    runner.close()


def test_the_seeds_here_were_not_used_for_tuning():
    assert NOMINAL_SEED not in TUNING_SEEDS and DISTURBANCE_SEED not in TUNING_SEEDS


def test_opens_the_door_and_drives_through():
    episode = one_episode("paper", "nominal", NOMINAL_SEED, 0)
    episode.validate()
    meta = episode.meta
    assert meta.success and meta.failure is None
    assert stage_names(episode) == [
        "approach", "reach", "grasp", "turn_handle", "pull_open", "handover",
        "push_open", "hold_door", "drive_through", "clear",
    ]
    progress = meta.stats["progress"]
    assert progress["handle_turned"] and progress["unlatched"] and progress["passed"]
    assert meta.stats["breaking_contact"] is None
    assert meta.stats["max_door_angle"] > 1.3
    assert meta.stats["mean_lateral_slip"] < 0.01  # m/s: the base never slides sideways by command
    # the record agrees with itself: stage indices follow the timeline, time runs at 10 Hz
    assert episode.stage_names == STAGES
    first_steps = [step for _, step in episode.meta.stage_timeline]
    for (name, start), end in zip(episode.meta.stage_timeline, first_steps[1:] + [episode.steps]):
        assert np.all(episode.stage[start:end] == STAGES.index(name))
    np.testing.assert_allclose(np.diff(episode.timestamp), 0.1, atol=1e-9)
    # the privileged record: the door rose from shut; the base ended past the wall
    door_angle = episode.privileged[:, index(PRIVILEGED_NAMES, "door_angle")]
    assert door_angle[0] == pytest.approx(0.0, abs=1e-3)
    assert door_angle.max() > 1.3
    assert episode.privileged[-1, index(PRIVILEGED_NAMES, "base_x")] > 0.4


def test_the_folding_hand_leaves_the_leaf_on_the_brace_and_the_brace_widens_it_before_the_drive(monkeypatch):
    """Having let go of the edge, the right hand steps off the back face before it folds: it
    brushes the leaf at most, no kick; and the base stands still until the left hand has pushed
    the leaf ``drive_brace_lead`` wider than it was when the drive-through began, then sets off."""
    from doorpass.expert.stages.drive_through import DriveThrough
    from doorpass.sim import names

    entered = []  # door angle when the drive-through stage began, rad
    seen = []  # (door angle rad, brace angle rad, base speed m/s, driving) each drive-through step
    hand_on_leaf = [0.0]  # largest right-hand/leaf contact force once the hand has let go, N
    enter, step, act = DriveThrough.enter, DriveThrough.step, DoorExpert.act

    def recording_entry(self, obs):
        entered.append(obs.door_angle)
        enter(self, obs)

    def recording(self, obs):
        outcome = step(self, obs)
        seen.append((obs.door_angle, self.brace_angle, obs.base_speed, self.driving))
        return outcome

    def watching(self):
        action = act(self)
        let_go = self.stage == "drive_through" or (
            self.stage == "hold_door" and self.stages["hold_door"].doing.__name__ in ("_step_off_leaf", "_fold_right")
        )
        model, data = self.world.model, self.world.data
        hand = {model.body(name).id for name in (names.gripper_body("right"),) + names.finger_bodies("right")}
        leaf = model.body(names.DOOR_BODY).id
        force = np.zeros(6)
        for k, contact in enumerate(data.contact[: data.ncon]):
            bodies = {int(model.geom_bodyid[contact.geom1]), int(model.geom_bodyid[contact.geom2])}
            if let_go and leaf in bodies and bodies & hand:
                mujoco.mj_contactForce(model, data, k, force)
                hand_on_leaf[0] = max(hand_on_leaf[0], float(force[0]))
        return action

    monkeypatch.setattr(DriveThrough, "enter", recording_entry)
    monkeypatch.setattr(DriveThrough, "step", recording)
    monkeypatch.setattr(DoorExpert, "act", watching)
    episode = one_episode("paper", "nominal", NOMINAL_SEED, 0)
    assert episode.meta.success
    angles, brace, speed, driving = (np.array(column) for column in zip(*seen))
    assert len(entered) == 1 and brace[0] == pytest.approx(entered[0] + ExpertConfig().stages.drive_brace_lead)
    assert hand_on_leaf[0] < 150.0  # a brush (folded from the edge, the hand kicked it at 300-600 N)
    set_off = int(np.argmax(driving))
    assert set_off > 0 and np.all(speed[:set_off] < 0.02)  # stood still while the brace pushed
    assert angles[set_off] > entered[0] + 0.5 * ExpertConfig().stages.drive_brace_lead


def test_the_left_arm_unfolds_while_the_door_is_pulled_and_goes_straight_on_to_the_lever(monkeypatch):
    """Folded while the pull begins (off the opening leaf), the left arm unfolds toward the lever
    once the door is past ``left_unfold_share`` of ``pull_angle``; the hand-over goes on from
    there, never back toward the folded pose."""
    from doorpass.sim import names

    stages = ExpertConfig().stages
    seen = []  # (stage, door angle rad, left arm joint targets (6,) rad, left arm on the leaf) per step
    act = DoorExpert.act

    def watching(self):
        action = act(self)
        model, data = self.world.model, self.world.data
        arm = {model.body(name).id for name in names.arm_bodies("left") + (names.gripper_body("left"),)}
        leaf = model.body(names.DOOR_BODY).id
        pairs = ({int(model.geom_bodyid[c.geom1]), int(model.geom_bodyid[c.geom2])} for c in data.contact[: data.ncon])
        touching = any(leaf in bodies and bodies & arm for bodies in pairs)
        seen.append((self.stage, self.observe().door_angle, self.motion.ik_arms["left"].copy(), touching))
        return action

    monkeypatch.setattr(DoorExpert, "act", watching)
    episode = one_episode("paper", "nominal", NOMINAL_SEED, 0)
    assert episode.meta.success
    home = home_arm_pose("left")["left"]  # the paper's door is left-hinged
    ready = np.array(stages.left_ready)
    pull = [(angle, joints, touching) for stage, angle, joints, touching in seen if stage == "pull_open"]
    early = [joints for angle, joints, _ in pull if angle < 0.9 * stages.left_unfold_share * stages.pull_angle]
    assert early and max(np.abs(joints - home).max() for joints in early) < 0.02  # held folded
    assert not any(touching for _, _, touching in pull)
    to_ready = [np.abs(joints - ready).max() for stage, _, joints, _ in seen if stage == "handover"]
    assert to_ready[0] < np.abs(home - ready).max() / 2  # more than half the way there at the hand-over
    unfolding = to_ready[: int(np.argmax(np.array(to_ready) < stages.joint_move_tol)) + 1]
    assert np.all(np.diff(unfolding) <= 1e-6)  # no fold on the way


def test_a_swing_the_arm_cannot_carry_far_enough_has_the_base_turn_the_rest_of_the_way():
    """``min_wide_angle`` 1.45: on this door the right arm runs out of reach before it, and the
    base, turning only as the door opens, stood still with it (``push_open`` timed out); after
    ``stall_time`` out of reach the base turns to the swing's last heading and the arm takes the
    door the rest of the way."""
    config = ExpertConfig()
    config.stages.min_wide_angle = 1.45
    episode = one_episode("paper", "nominal", NOMINAL_SEED, 0, config=config)
    assert episode.meta.success
    hold = dict(episode.meta.stage_timeline)["hold_door"]
    assert episode.privileged[hold, index(PRIVILEGED_NAMES, "door_angle")] >= config.stages.min_wide_angle


def test_unreachable_handle_is_a_reported_failure():
    """The grasp pose moved 0.9 m back (a user's odd preset): the episode ends with the cause."""
    config = ExpertConfig()
    config.stages.grasp_base_x = -1.75
    config.stages.unfold_clearance = 0.0
    episode = one_episode("paper", "nominal", NOMINAL_SEED, 1, ["episode.time_limit=30"], config=config)
    assert not episode.meta.success
    assert episode.meta.failure.startswith("reach: handle out of reach")
    assert episode.steps < 300  # reported as soon as it is known, no waiting for the time limit


def test_door_pushed_shut_sends_the_expert_back():
    """A push shuts the door while it is pulled open and tears the lever out of the hand: the
    expert notices, lets go, and starts again from the approach instead of carrying on."""
    episode = one_episode("paper", "disturbance", DISTURBANCE_SEED, 0, ["episode.time_limit=30", HARD_PUSH])
    stats = episode.meta.stats
    assert stats["push_started"] is not None
    assert stats["recoveries"] >= 1
    stages = stage_names(episode)
    back = stages.index("recover")
    assert stages[back - 1] == "pull_open" and stages[back + 1] == "approach"
    assert "pull_open" in stages[back + 1 :]  # it opened the door again
    assert any("pulling" in cause for cause in stats["recovery_causes"])


def test_a_pull_that_stalls_near_its_end_goes_on_to_the_hand_over():
    """``real`` episode 1 of ``DISTURBANCE_SEED``: the closer holds the door short of the pull's
    end margin; within ``pull_stall_margin`` of ``pull_angle`` the hand-over goes on from there,
    no new attempt."""
    stages = ExpertConfig().stages
    episode = one_episode("real", "disturbance", DISTURBANCE_SEED, 1)
    assert episode.meta.success and episode.meta.stats["recoveries"] == 0
    handover = dict(episode.meta.stage_timeline)["handover"]
    door_angle = episode.privileged[handover, index(PRIVILEGED_NAMES, "door_angle")]
    assert stages.pull_angle - stages.pull_stall_margin <= door_angle < stages.pull_angle - stages.pull_end_margin


def test_after_a_recovery_the_base_sets_off_while_the_closer_latches_the_door():
    """The same stalled pull started again (``pull_stall_margin`` 0): the approach begins again
    once the door has swung within ``recover_shut_angle`` of shut, before it has latched, and the
    hand goes for the lever only once it has."""
    config = ExpertConfig()
    config.stages.pull_stall_margin = 0.0
    episode = one_episode("real", "disturbance", DISTURBANCE_SEED, 1, config=config)
    assert episode.meta.success
    assert episode.meta.stats["recovery_causes"] == ["pull_open: door stopped following the pull"]
    stages = stage_names(episode)
    back = stages.index("recover")
    assert stages[back + 1 : back + 3] == ["approach", "reach"]
    first_step = [step for _, step in episode.meta.stage_timeline]
    latched = episode.privileged[:, index(PRIVILEGED_NAMES, "latched")] > 0.5
    door_angle = episode.privileged[:, index(PRIVILEGED_NAMES, "door_angle")]
    approach, reach = first_step[back + 1], first_step[back + 2]
    assert not latched[approach] and door_angle[approach] < ExpertConfig().stages.recover_shut_angle
    assert latched[reach]


def test_too_many_recoveries_end_the_episode():
    """With no recovery allowed, the first door pushed shut fails the episode where it happened."""
    config = ExpertConfig()
    config.stages.max_recoveries = 0
    overrides = ["episode.time_limit=30", HARD_PUSH]
    episode = one_episode("paper", "disturbance", DISTURBANCE_SEED, 0, overrides, config=config)
    meta = episode.meta
    assert not meta.success
    assert meta.failure.startswith("pull_open: gave up after 0 recoveries (")
    assert meta.stats["recoveries"] == 1 and "recover" not in stage_names(episode)
    assert episode.stage[-1] == STAGES.index("pull_open")


def test_a_stage_over_its_timeout_ends_the_episode():
    """The approach takes about 6 s; with a 2 s stage timeout the episode ends in it."""
    config = ExpertConfig()
    config.stages.stage_timeout = 2.0
    episode = one_episode("paper", "nominal", NOMINAL_SEED, 0, ["episode.time_limit=10"], config=config)
    assert episode.meta.failure == "approach: timed out"
    assert stage_names(episode) == ["approach"]
    assert episode.steps == 22  # the 22nd step finds the stage 2.1 s old (the step is recorded)


def test_a_reset_expert_acts_as_a_new_one():
    """``reset`` starts an episode afresh: an expert that has driven an episode before acts, bit
    for bit, as a new one would (no planner state, not even the MPC solver's warm start, carries
    over)."""
    world = DoorWorld(load_sim_config("paper"))

    def actions(expert: DoorExpert, index: int, steps: int) -> np.ndarray:
        world.reset(draw_scene(world.config, scene_seed(NOMINAL_SEED, index)))
        expert.reset()
        low, high = world.action_limits()
        taken = []
        for _ in range(steps):
            taken.append(np.clip(expert.act(), low, high))
            world.apply_action(taken[-1])
            world.step()
        return np.array(taken)

    try:
        used = DoorExpert(world, ExpertConfig())
        actions(used, 0, 60)
        again = actions(used, 1, 40)
        new = actions(DoorExpert(world, ExpertConfig()), 1, 40)
    finally:
        world.close()
    assert np.abs(new[:, :2]).max() > 0.05  # the base drove: the MPC was at work
    assert np.array_equal(again, new)


def test_rendered_episode_has_every_camera():
    config = load_sim_config("paper", ["episode.time_limit=1.0"])
    episode = run_episode(config, "paper", "nominal", NOMINAL_SEED, 2, render=True)
    episode.validate()
    assert episode.steps == 10
    for camera in CAMERAS:
        assert episode.images[camera].shape == (10, config.images.height, config.images.width, 3)
        assert episode.images[camera].std() > 1.0  # real pictures, not blank frames
    meta = episode.meta
    assert (meta.collection_seed, meta.index, meta.preset, meta.scenario) == (NOMINAL_SEED, 2, "paper", "nominal")
    assert meta.failure == "approach: time limit of 1 s" and not meta.success
    assert {"joint_limit_events", "collision_events", "max_lateral_slip", "max_door_angle"} <= set(meta.stats)


def test_the_expert_plans_where_the_base_will_be_when_its_delayed_command_runs():
    """With commands executed two periods late, the expert's MPC holds the two base commands on
    their way, and the pose the plan starts from is the measured one carried through them."""
    world = DoorWorld(load_sim_config("paper", ["sensors.enabled=true", "sensors.action_delay=2"]))
    try:
        world.reset(draw_scene(world.config, scene_seed(NOMINAL_SEED, 0)))
        expert = DoorExpert(world, ExpertConfig())
        expert.reset()
        assert world.command_delay == expert.motion.mpc.command_delay == 2
        issued = []
        while len(issued) < 150 and (len(issued) < 2 or abs(issued[-1][0]) < 0.1):  # until the base drives
            action = expert.act()
            issued.append(action[:2].copy())
            world.apply_action(action)
            world.step()
        measured = expert.observe().base_pose
        dt = world.control_dt
        x, y, yaw = measured
        for v, omega in issued[-2:]:
            x, y, yaw = x + v * np.cos(yaw) * dt, y + v * np.sin(yaw) * dt, yaw + omega * dt
        assert abs(issued[-1][0]) >= 0.1  # moving, so the prediction differs from the measurement
        np.testing.assert_allclose(expert.motion.mpc.predicted(measured), [x, y, yaw], atol=1e-9)
    finally:
        world.close()
