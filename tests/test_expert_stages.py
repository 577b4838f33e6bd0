"""The expert's stage machine and rollout in the real simulated world (cameras off unless asked)."""

from __future__ import annotations

import numpy as np
import pytest

from doorpass.expert.config import ExpertConfig
from doorpass.expert.rollout import EpisodeRunner, run_episode
from doorpass.expert.stages import STAGES
from doorpass.layout import CAMERAS, PRIVILEGED_NAMES, index
from doorpass.sim.config import load_sim_config


def stage_names(episode) -> list[str]:
    return [stage for stage, _ in episode.meta.stage_timeline]


@pytest.fixture(scope="module")
def runner() -> EpisodeRunner:
    runner = EpisodeRunner(load_sim_config("paper", ["episode.time_limit=30"]))
    yield runner
    runner.close()


def test_opens_the_door_and_drives_through():
    runner = EpisodeRunner(load_sim_config("paper"))
    try:
        episode = runner.run("paper", "nominal", 0, 0, render=False)
    finally:
        runner.close()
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


def test_unreachable_handle_is_a_reported_failure():
    """The grasp pose moved 0.9 m back (a user's odd preset): the episode ends with the cause."""
    config = ExpertConfig()
    config.stages.grasp_base_x = -1.75
    config.stages.unfold_clearance = 0.0
    runner = EpisodeRunner(load_sim_config("paper", ["episode.time_limit=30"]), config)
    try:
        episode = runner.run("paper", "nominal", 0, 1, render=False)
    finally:
        runner.close()
    assert not episode.meta.success
    assert episode.meta.failure.startswith("reach: handle out of reach")
    assert episode.steps < 300  # reported as soon as it is known, no waiting for the time limit


def test_door_pushed_shut_sends_the_expert_back(runner):
    """The disturbance scenario pushes the door shut while it is pulled open: the expert notices,
    lets go, and starts again from the approach instead of carrying on."""
    episode = runner.run("paper", "disturbance", 7, 0, render=False)
    stats = episode.meta.stats
    assert stats["push_started"] is not None
    assert stats["recoveries"] >= 1
    stages = stage_names(episode)
    back = stages.index("recover")
    assert stages[back - 1] == "pull_open" and stages[back + 1] == "approach"
    assert "pull_open" in stages[back + 1 :]  # it opened the door again
    assert any("pulling" in cause for cause in stats["recovery_causes"])


def test_rendered_episode_has_every_camera():
    config = load_sim_config("paper", ["episode.time_limit=1.0"])
    episode = run_episode(config, "paper", "nominal", 3, 2, render=True)
    episode.validate()
    assert episode.steps == 10
    for camera in CAMERAS:
        assert episode.images[camera].shape == (10, config.images.height, config.images.width, 3)
        assert episode.images[camera].std() > 1.0  # real pictures, not blank frames
    meta = episode.meta
    assert (meta.collection_seed, meta.index, meta.preset, meta.scenario) == (3, 2, "paper", "nominal")
    assert meta.failure == "approach: time limit of 1 s" and not meta.success
    assert {"joint_limit_events", "collision_events", "max_lateral_slip", "max_door_angle"} <= set(meta.stats)
