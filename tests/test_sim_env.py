"""The Gymnasium environment: registration, observations, info, bad actions, endings."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import doorpass.sim.env  # noqa: F401  (registers doorpass/DoorPass-v0)
from doorpass.layout import ACTION_NAMES, CAMERAS, PRIVILEGED_NAMES, STATE_NAMES, index
from doorpass.sim import draw_scene, names


@pytest.fixture(scope="module")
def env():
    env = gym.make("doorpass/DoorPass-v0", preset="none", scenario="nominal")
    yield env
    env.close()


def _fresh_python(code: str) -> list:
    """What ``code`` prints as JSON, run by a new interpreter with ``MUJOCO_GL`` unset."""
    environment = {key: value for key, value in os.environ.items() if key != "MUJOCO_GL"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=environment)
    return json.loads(out.stdout)


def test_importing_doorpass_and_its_configs_has_no_side_effects():
    code = (
        "import json, os, sys, doorpass, doorpass.sim, doorpass.sim.config, doorpass.sim.scene, doorpass.sim.names\n"
        "print(json.dumps([os.environ.get('MUJOCO_GL'), [m for m in ('gymnasium', 'mujoco') if m in sys.modules]]))"
    )
    assert _fresh_python(code) == [None, []]


def test_the_env_module_registers_the_env_and_the_world_renders_headless_by_default():
    code = (
        "import json, os, gymnasium, doorpass.sim.env\n"
        "env = gymnasium.make('doorpass/DoorPass-v0', preset='none', overrides=['images.height=12', 'images.width=16'])\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(json.dumps([os.environ.get('MUJOCO_GL'), list(obs['head'].shape), float(obs['head'].std())]))"
    )
    gl, shape, spread = _fresh_python(code)
    assert gl == "egl" and shape == [12, 16, 3] and spread > 0.0


def test_reset_and_step_give_images_state_and_stage_info(env):
    obs, info = env.reset(seed=7)
    assert set(obs) == set(CAMERAS) | {"state"}
    for camera in CAMERAS:
        assert obs[camera].shape == (180, 240, 3) and obs[camera].dtype == np.uint8
        assert obs[camera].std() > 1.0  # a picture, not a blank frame
    assert obs["state"].shape == (len(STATE_NAMES),) and obs["state"].dtype == np.float32
    assert env.observation_space.contains(obs)
    json.dumps(info["scene"])
    world = env.unwrapped.world
    obs, reward, terminated, truncated, info = env.step(world.hold_action())
    assert info["privileged"].shape == (len(PRIVILEGED_NAMES),)
    for key in ("handle_turned", "unlatched", "passed", "success", "failure", "stats"):
        assert key in info
    assert info["stats"]["max_door_angle"] == pytest.approx(0.0, abs=1e-3)
    assert info["privileged"][index(PRIVILEGED_NAMES, "latched")] == 1.0
    assert (reward, terminated, truncated, info["success"], info["failure"]) == (0.0, False, False, False, None)


def test_action_of_wrong_shape_is_refused_naming_the_expected_shape(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(17,\)"):
        env.step(np.zeros(16))
    with pytest.raises(ValueError, match=r"\(17,\)"):
        env.step(np.zeros((2, 17)))
    with pytest.raises(ValueError, match="17 numbers"):
        env.step(["fast"] * 17)


def test_nan_action_is_refused_naming_the_entry(env):
    env.reset(seed=0)
    action = env.unwrapped.world.hold_action()
    action[index(ACTION_NAMES, "left_arm_j3")] = np.nan
    with pytest.raises(ValueError, match="left_arm_j3"):
        env.step(action)


def test_out_of_range_action_is_clamped_to_the_documented_limits(env):
    env.reset(seed=0)
    world = env.unwrapped.world
    action = world.hold_action()
    action[index(ACTION_NAMES, "base_v")] = 9.0
    action[index(ACTION_NAMES, "lift")] = 5.0
    action[index(ACTION_NAMES, "right_gripper")] = -3.0
    action[index(ACTION_NAMES, "left_arm_j2")] = 10.0
    clamped = world.apply_action(action)
    assert clamped[index(ACTION_NAMES, "base_v")] == 0.5
    assert clamped[index(ACTION_NAMES, "lift")] == 0.5
    assert clamped[index(ACTION_NAMES, "right_gripper")] == 0.0
    assert clamped[index(ACTION_NAMES, "left_arm_j2")] == pytest.approx(2.268)
    low, high = world.action_limits()
    assert np.allclose(env.action_space.low, low) and np.allclose(env.action_space.high, high)
    obs, *_ = env.step(action)
    assert obs["state"][index(STATE_NAMES, "base_v")] <= 0.5 + 1e-3


def test_unstable_simulation_ends_the_episode_and_returns_no_bad_data(env, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to ./MUJOCO_LOG.TXT
    obs, _ = env.reset(seed=0)
    world = env.unwrapped.world
    world.data.qvel[:] = 1e20  # a blow-up, as a bad contact or gain would cause
    obs_after, reward, terminated, truncated, info = env.step(world.hold_action())
    assert terminated and not truncated
    assert info["failure"] == "unstable" and not info["success"]
    assert "unstable" in info
    for key in obs:
        assert np.array_equal(obs_after[key], obs[key])  # the last good observation, not garbage
    with pytest.raises(RuntimeError, match="reset"):
        env.step(world.hold_action())


def test_episode_is_truncated_at_the_time_limit():
    env = gym.make("doorpass/DoorPass-v0", preset="none", overrides=["episode.time_limit=0.3"])
    env.reset(seed=0)
    hold = env.unwrapped.world.hold_action()
    endings = [env.step(hold)[2:4] for _ in range(3)]
    assert endings[:2] == [(False, False), (False, False)]
    assert endings[2] == (False, True)
    env.close()


def test_base_wholly_past_the_doorway_is_success(env):
    env.reset(seed=0)
    world = env.unwrapped.world
    world.reset(dataclasses.replace(world.scene, start_x=0.75, start_yaw=0.0))
    obs, reward, terminated, truncated, info = env.step(world.hold_action())
    assert info["passed"] and info["success"] and terminated and reward == 1.0


def test_base_across_the_wall_plane_but_not_wholly_through_is_no_success(env):
    env.reset(seed=0)
    world = env.unwrapped.world
    world.reset(dataclasses.replace(world.scene, start_x=0.3, start_yaw=0.0))
    *_, info = env.step(world.hold_action())
    assert not info["passed"] and not info["success"]


def test_driving_into_the_wall_is_a_breaking_collision(env):
    env.reset(seed=0)
    world = env.unwrapped.world
    world.reset(dataclasses.replace(world.scene, start_x=-0.5, start_y=-1.3, start_yaw=0.0))
    action = world.hold_action()
    action[index(ACTION_NAMES, "base_v")] = 0.5
    for _ in range(20):
        *_, terminated, truncated, info = env.step(action)
        if terminated:
            break
    assert terminated and info["failure"] == "collision"
    assert info["stats"]["breaking_contact"].endswith(f"/{names.WALL_GEOMS[1]}")  # the handle side's wall
    # the robot's body on the wall is both a watched and an unintended contact, counted once per step
    assert 1 <= info["stats"]["collision_events"] <= info["stats"]["contact_steps"]


def test_same_seed_gives_the_same_scene_and_first_frame():
    first = gym.make("doorpass/DoorPass-v0", preset="paper")
    second = gym.make("doorpass/DoorPass-v0", preset="paper")
    obs_a, info_a = first.reset(seed=123)
    obs_b, info_b = second.reset(seed=123)
    assert info_a["scene"] == info_b["scene"]
    for key in obs_a:
        assert np.array_equal(obs_a[key], obs_b[key])
    _, info_c = first.reset(seed=124)
    assert info_c["scene"] != info_a["scene"]
    first.close()
    second.close()


def test_unknown_scenario_and_preset_are_refused():
    from doorpass.errors import ConfigError

    with pytest.raises(ValueError, match="scenario"):
        gym.make("doorpass/DoorPass-v0", scenario="windy")
    with pytest.raises(ConfigError, match="preset"):
        gym.make("doorpass/DoorPass-v0", preset="nope")


def test_draw_scene_is_a_function_of_config_and_seed_alone():
    from doorpass.sim import load_sim_config

    config = load_sim_config("paper")
    assert draw_scene(config, 5) == draw_scene(config, 5)


def test_passes_gymnasiums_env_checker():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("doorpass/DoorPass-v0", preset="paper", render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # advice about unbounded state and non-normalized actions
        check_env(env.unwrapped)
    env.reset(seed=1)
    frame = env.render()
    assert frame.shape == (env.unwrapped.config.images.video_height, env.unwrapped.config.images.video_width, 3)
    env.close()


def test_robot_in_its_home_pose_fits_through_the_open_doorway(env):
    """With the door held wide open, driving straight from the nominal start passes cleanly."""
    env.reset(seed=0)
    world = env.unwrapped.world
    m, d = world.model, world.data
    d.eq_active[m.equality(names.LATCH_EQUALITY).id] = 0
    hinge = m.joint(names.DOOR_HINGE_JOINT)
    action = world.hold_action()
    action[index(ACTION_NAMES, "base_v")] = 0.4
    for _ in range(60):
        d.qpos[hinge.qposadr[0]] = 1.7  # held wide open, as the other arm would
        d.qvel[hinge.dofadr[0]] = 0.0
        *_, terminated, truncated, info = env.step(action)
        if terminated:
            break
    assert info["success"] and info["failure"] is None
    assert info["stats"]["contact_steps"] == info["stats"]["collision_events"] == 0
