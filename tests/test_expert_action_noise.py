"""DART noise: the world executes the expert's action plus noise, the episode records the expert's."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from doorpass.data import EpisodeStore
from doorpass.expert.action_noise import ActionNoise, ActionNoiseConfig
from doorpass.expert.rollout import EpisodeRunner
from doorpass.layout import ACTION_NAMES
from doorpass.seeding import TUNING_SEEDS
from doorpass.sim.config import load_sim_config


def test_noise_is_seeded_correlated_and_spares_the_grippers():
    config = ActionNoiseConfig(scale=1.0)
    first = ActionNoise(config, seed=3, control_dt=0.1)
    samples = np.array([first.sample() for _ in range(4000)])
    again = ActionNoise(config, seed=3, control_dt=0.1)
    assert np.array_equal(samples[:10], np.array([again.sample() for _ in range(10)]))
    grippers = [ACTION_NAMES.index("left_gripper"), ACTION_NAMES.index("right_gripper")]
    assert np.all(samples[:, grippers] == 0)
    sigma = config.sigmas() * first.episode_scale
    moving = sigma > 0
    assert np.allclose(samples[:, moving].std(axis=0), sigma[moving], rtol=0.25)  # stationary std
    lag1 = np.mean([np.corrcoef(samples[:-1, i], samples[1:, i])[0, 1] for i in np.flatnonzero(moving)])
    assert lag1 == pytest.approx(np.exp(-0.1 / config.correlation_time), abs=0.05)  # OU correlation
    with pytest.raises(ValueError, match="scale"):
        ActionNoiseConfig(scale=-1.0)


def test_the_expert_corrects_the_perturbation_and_its_clean_action_is_recorded():
    sim = load_sim_config("paper", ["episode.time_limit=3.0"])
    runner = EpisodeRunner(sim)
    try:
        clean = runner.run("paper", "nominal", 31, 0, render=False)
        noisy = runner.run("paper", "nominal", 31, 0, render=False, action_noise=ActionNoiseConfig(scale=1.0))
    finally:
        runner.close()
    assert clean.meta.stats["action_noise_scale"] == 0.0 and noisy.meta.stats["action_noise_scale"] > 0.0
    assert np.array_equal(clean.state[0], noisy.state[0]) and np.allclose(clean.action[0], noisy.action[0], atol=1e-4)
    assert not np.allclose(clean.state[-1], noisy.state[-1], atol=1e-4)  # the noise moved the robot
    # the recorded labels are the expert's own: smooth, unlike the executed OU-perturbed commands
    base_v = ACTION_NAMES.index("base_v")
    assert np.abs(np.diff(noisy.action[:, base_v])).max() <= 0.6 * 0.1 + 1e-6  # the MPC's accel limit


@pytest.mark.slow
def test_the_real_expert_passes_the_door_through_collect(tmp_path):
    """A whole episode on a seed nobody tuned on: collected by ``doorpass collect``, it succeeds."""
    seed = 31
    assert seed not in TUNING_SEEDS
    store = tmp_path / "demos.zarr"
    command = [sys.executable, "-m", "doorpass.cli", "collect", "--store", str(store), "--episodes", "1",
               "--workers", "1", "--seed", str(seed), "--json"]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["successes"] == 1, summary
    episode = EpisodeStore.open(store).read_episode(EpisodeStore.open(store).keys()[0])
    stages = [name for name, _ in episode.meta.stage_timeline]
    assert stages[-1] == "clear" and "drive_through" in stages
    assert episode.meta.stats["progress"]["passed"] and episode.steps > 300
