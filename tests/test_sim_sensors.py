"""Sensors and timing: off, the world reads exactly; on, the documented errors, the same every time."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from doorpass.errors import ConfigError
from doorpass.layout import ACTION_NAMES, STATE_NAMES, index
from doorpass.sim import DoorWorld, draw_scene, load_sim_config

SEED = 8
ON = ["sensors.enabled=true"]
SMALL_IMAGES = ["images.height=48", "images.width=64"]


@pytest.fixture(scope="module")
def worlds():
    """(perfect, with sensors) worlds of the paper's scene, small images."""
    perfect = DoorWorld(load_sim_config("paper", SMALL_IMAGES))
    sensing = DoorWorld(load_sim_config("paper", SMALL_IMAGES + ON))
    yield perfect, sensing
    perfect.close()
    sensing.close()


def _drive(world: DoorWorld, steps: int, v: float = 0.3, omega: float = 0.2) -> list[np.ndarray]:
    """Reset to scene ``SEED`` and drive the base; the state (20,) after each step."""
    world.reset(draw_scene(world.config, SEED))
    action = world.hold_action()
    action[index(ACTION_NAMES, "base_v")], action[index(ACTION_NAMES, "base_omega")] = v, omega
    states = []
    for _ in range(steps):
        world.apply_action(action)
        world.step()
        states.append(world.state())
    return states


def _true_odometry(world: DoorWorld) -> np.ndarray:
    return world._pose_in_start_frame()


def test_sensors_off_read_the_world_exactly(worlds):
    perfect, _ = worlds
    scene = draw_scene(perfect.config, SEED)
    assert scene.sensors is None and "sensors" not in scene.to_json()
    _drive(perfect, 20)
    assert np.array_equal(perfect.state()[:3], _true_odometry(perfect).astype(np.float32))
    assert perfect.stamp() == perfect.time
    assert np.array_equal(perfect.render("head"), perfect.cameras.render(perfect.data, "head"))


def test_sensors_on_draw_the_same_errors_and_noise_every_time(worlds):
    _, sensing = worlds
    first = _drive(sensing, 15)
    image = sensing.render("left_wrist")
    sensing.state()  # asking again changes nothing
    second = _drive(sensing, 15)
    assert all(np.array_equal(a, b) for a, b in zip(first, second))
    assert np.array_equal(sensing.render("left_wrist"), image)
    errors = draw_scene(sensing.config, SEED).sensors
    assert errors is not None and draw_scene(sensing.config, SEED).to_json()["sensors"]["blur"] == list(errors.blur)
    paper, noisy = draw_scene(load_sim_config("paper"), SEED), draw_scene(sensing.config, SEED)
    assert dataclasses.replace(noisy, sensors=None) == paper  # drawn after all else: the scene is the same


def test_odometry_drifts_by_its_drawn_scale_and_heading_errors(worlds):
    _, sensing = worlds
    config = sensing.config.sensors
    errors = draw_scene(sensing.config, SEED).sensors
    states = _drive(sensing, 50, v=-0.3, omega=0.0)  # backing away from the wall
    true = _true_odometry(sensing)
    odom = states[-1][:3].astype(np.float64)
    travelled = float(np.hypot(*true[:2]))
    assert travelled > 1.0
    # heading: the drift rate times the time, within the reading's noise
    assert odom[2] - true[2] == pytest.approx(errors.odometry_yaw_drift * 5.0, abs=4 * config.odometry_noise)
    # distance: scaled by the drawn error (the drifting heading bends the path a little)
    assert float(np.hypot(*odom[:2])) == pytest.approx(errors.odometry_scale * travelled, abs=4 * config.odometry_noise)
    assert abs(errors.odometry_scale - 1.0) <= config.odometry_scale_error


def test_reading_noise_has_the_configured_spread(worlds):
    _, sensing = worlds
    config = sensing.config.sensors
    states = np.array(_drive(sensing, 120, v=0.0, omega=0.0)[20:], dtype=np.float64)  # standing still
    lift, joint = index(STATE_NAMES, "lift"), index(STATE_NAMES, "left_arm_j2")
    for column, sigma in ((lift, config.joint_noise), (joint, config.joint_noise), (index(STATE_NAMES, "base_v"), config.velocity_noise)):
        spread = float(np.std(np.diff(states[:, column])) / math.sqrt(2))  # the steady part cancels
        assert spread == pytest.approx(sigma, rel=0.3), STATE_NAMES[column]


def _true_speed(world: DoorWorld) -> float:
    """The base's true forward speed, m/s."""
    yaw = world.data.qpos[world._base_qpos[2]]
    vx, vy = world.data.qvel[world._base_dof[:2]]
    return float(math.cos(yaw) * vx + math.sin(yaw) * vy)


def test_a_command_is_executed_one_control_period_late(worlds):
    speeds = []
    for world in worlds:
        world.reset(draw_scene(world.config, SEED))
        action = world.hold_action()
        action[index(ACTION_NAMES, "base_v")] = 0.4
        readings = []
        for _ in range(3):
            world.apply_action(action)
            world.step()
            readings.append(_true_speed(world))
        speeds.append(readings)
    perfect, late = speeds
    assert perfect[0] > 0.2  # perfect: moving after the first period
    assert abs(late[0]) < 0.02 and late[1] == pytest.approx(perfect[0], abs=0.02)  # one period late


def test_images_get_the_drawn_exposure_blur_and_noise(worlds):
    _, sensing = worlds
    sensing.reset(draw_scene(sensing.config, SEED))
    errors = sensing.scene.sensors
    raw = sensing.cameras.render(sensing.data, "head").astype(np.float64)
    seen = sensing.render("head").astype(np.float64)
    k = 0  # head
    unclipped = raw * errors.exposure[k] < 250
    assert seen[unclipped].mean() == pytest.approx(raw[unclipped].mean() * errors.exposure[k], rel=0.03)
    # blur takes out the finest detail; noise puts back about pixel_noise of it
    detail = lambda image: float(np.abs(np.diff(image, axis=1)).mean())  # noqa: E731
    sharp_world = DoorWorld(load_sim_config("paper", SMALL_IMAGES + ON + ["sensors.pixel_noise=0", "sensors.blur=[1.0, 1.0]"]))
    try:
        sharp_world.reset(draw_scene(sharp_world.config, SEED))
        blurred = sharp_world.render("head").astype(np.float64)
        plain = sharp_world.cameras.render(sharp_world.data, "head").astype(np.float64) * sharp_world.scene.sensors.exposure[k]
        assert detail(blurred) < 0.8 * detail(np.clip(plain, 0, 255))
    finally:
        sharp_world.close()


def test_recorded_timestamps_jitter_within_a_quarter_period_and_keep_their_order(worlds):
    _, sensing = worlds
    sensing.reset(draw_scene(sensing.config, SEED))
    offsets, stamps = [], []
    for _ in range(60):
        sensing.apply_action(sensing.hold_action())
        sensing.step()
        stamps.append(sensing.stamp())
        offsets.append(sensing.stamp() - sensing.time)
    offsets = np.array(offsets)
    assert np.all(np.diff(stamps) > 0)
    assert np.abs(offsets).max() <= sensing.control_dt / 4 + 1e-12
    assert float(offsets.std()) == pytest.approx(sensing.config.sensors.timestamp_jitter, rel=0.4)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("sensors.joint_noise=-0.1", "'sensors.joint_noise': must not be negative"),
        ("sensors.action_delay=-1", "'sensors.action_delay': must not be negative"),
        ("sensors.exposure=[1.2, 0.8]", "'sensors.exposure': the low end 1.2 exceeds the high end 0.8"),
        ("sensors.exposure=[0.0, 0.8]", "'sensors': exposure must be positive"),
    ],
)
def test_bad_sensor_settings_name_the_key(override, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_sim_config("paper", [override])
