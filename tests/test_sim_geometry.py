"""The door's shape: drawn per scene, built into the model, mirrored for the other hinge side."""

from __future__ import annotations

import dataclasses
import re

import mujoco
import numpy as np
import pytest

from doorpass.errors import ConfigError
from doorpass.expert.config import ExpertConfig
from doorpass.expert.door_fit import fit_to_door, lever_pivot_y
from doorpass.expert.rollout import EpisodeRunner
from doorpass.sim import DoorWorld, draw_scene, load_sim_config, names
from doorpass.sim.door_geometry import PAPER_DOOR, DoorGeometry

SMALL_IMAGES = ["images.height=24", "images.width=32"]
SEEDS = range(40)


@pytest.fixture(scope="module")
def world():
    world = DoorWorld(load_sim_config("varied", SMALL_IMAGES))
    yield world
    world.close()


def _set_door(world: DoorWorld, geometry: DoorGeometry, door_angle: float, handle_angle: float) -> None:
    """``world`` reset to a scene with the door ``geometry``, the door and lever at these angles."""
    scene = dataclasses.replace(draw_scene(world.config, 0), geometry=geometry, start_x=-3.0)
    world.reset(scene)
    d = world.data
    d.eq_active[world.door.latch] = 0
    d.qpos[world.door.hinge_qpos] = door_angle
    d.qpos[world.door.handle_qpos] = handle_angle
    mujoco.mj_forward(world.model, d)


def test_the_paper_preset_keeps_the_paper_door_and_its_scene_record():
    scene = draw_scene(load_sim_config("paper"), 7)
    assert scene.geometry == PAPER_DOOR and "geometry" not in scene.to_json()
    assert (PAPER_DOOR.opening_half_width, PAPER_DOOR.hinge_offset, PAPER_DOOR.grip_from_pivot) == (0.45, 0.475, 0.085)


def test_varied_scenes_draw_every_shape_within_its_range_and_both_hinge_sides():
    config = load_sim_config("varied")
    shape = config.randomization.geometry
    scenes = [draw_scene(config, seed) for seed in SEEDS]
    for scene in scenes:
        g = scene.geometry
        for name in ("leaf_width", "handle_height", "lever_length", "frame_depth"):
            low, high = getattr(shape, name)
            assert low <= getattr(g, name) <= high, name
        assert scene.to_json()["geometry"]["hinge_side"] == g.hinge_side
    sides = [scene.geometry.hinge_side for scene in scenes]
    assert 10 <= sides.count("left") <= 30 and set(sides) == {"left", "right"}
    assert np.ptp([s.geometry.leaf_width for s in scenes]) > 0.15
    assert draw_scene(config, 3) == draw_scene(config, 3)
    # the shape is drawn after everything else: the rest of a varied scene is the paper's
    paper = draw_scene(load_sim_config("paper"), 3)
    assert dataclasses.replace(draw_scene(config, 3), geometry=PAPER_DOOR) == paper


def test_the_model_is_built_to_the_drawn_shape(world):
    for seed in range(6):
        scene = draw_scene(world.config, seed)
        g = scene.geometry
        world.reset(scene)
        m, d = world.model, world.data
        assert world.geometry == g
        doorway = m.site(names.DOORWAY_SITE)
        assert doorway.size[1] == pytest.approx(g.opening_half_width)
        assert d.site(names.DOORWAY_SITE).xpos[0] == pytest.approx(g.frame_depth / 2)
        leaf = m.geom(names.DOOR_LEAF_GEOM)
        assert 2 * leaf.size[1] == pytest.approx(g.leaf_width)
        pivot = d.body(names.HANDLE_BODY).xpos
        assert pivot[2] == pytest.approx(g.handle_height) and pivot[1] == pytest.approx(lever_pivot_y(g))
        lever = m.geom(names.HANDLE_GEOM)
        assert 2 * lever.size[1] == pytest.approx(g.lever_length)
        grip = d.site(names.HANDLE_GRIP_SITE).xpos
        assert np.linalg.norm(grip - pivot) == pytest.approx(g.grip_from_pivot)
        assert np.sign(d.site(names.DOOR_HINGE_SITE).xpos[1]) == g.side
        # the lever points from the free edge toward the hinge
        assert abs(grip[1] - d.site(names.DOOR_HINGE_SITE).xpos[1]) < abs(pivot[1] - d.site(names.DOOR_HINGE_SITE).xpos[1])


def test_a_right_hinged_door_is_the_mirror_image_of_the_left_hinged_one(world):
    left = DoorGeometry(0.86, 1.05, 0.14, 0.16, "left")
    right = dataclasses.replace(left, hinge_side="right")
    parts = [names.DOOR_LEAF_GEOM, names.HANDLE_GEOM, names.ROSE_GEOM, names.KICKPLATE_GEOM]
    where = {}
    for geometry in (left, right):
        _set_door(world, geometry, door_angle=0.6, handle_angle=-0.4)
        d = world.data
        where[geometry.hinge_side] = (
            np.array([d.geom(p).xpos for p in parts] + [d.site(names.HANDLE_GRIP_SITE).xpos, d.site(names.DOOR_EDGE_SITE).xpos]),
            np.array([d.geom(p).xmat.reshape(3, 3)[:, 1] for p in parts[:1]]),
        )
    mirror = np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(where["right"][0], where["left"][0] * mirror, atol=1e-9)
    # the leaf's frame mirrors too (its y axis across the leaf keeps its line)
    np.testing.assert_allclose(np.abs(where["right"][1]), np.abs(where["left"][1] * mirror), atol=1e-9)


@pytest.mark.parametrize("side", ["left", "right"])
def test_on_either_side_pressing_the_lever_unlatches_and_pulling_opens_the_door(world, side):
    geometry = DoorGeometry(0.9, 1.0, 0.13, 0.12, side)
    scene = dataclasses.replace(draw_scene(world.config, 1), geometry=geometry, start_x=-3.0)
    world.reset(scene)
    m, d = world.model, world.data
    lever, leaf = m.body(names.HANDLE_BODY).id, m.body(names.DOOR_BODY).id
    for _ in range(100):  # 0.2 s: 40 N down at the grip, then 300 N toward the robot on the leaf
        mujoco.mj_applyFT(m, d, np.array([0, 0, -40.0]), np.zeros(3), d.site(names.HANDLE_GRIP_SITE).xpos, lever, d.qfrc_applied)
        mujoco.mj_step(m, d)
        d.qfrc_applied[:] = 0
        world.door.update_latch(d, world.progress)
    assert world.handle_angle() < -world.config.door.unlatch_angle and not world.latched()
    for _ in range(250):
        d.xfrc_applied[leaf, :3] = (-300.0, 0.0, 0.0)
        mujoco.mj_step(m, d)
    assert world.door_angle() > 0.3


def test_the_world_builds_a_model_only_for_a_new_shape(world):
    scene = draw_scene(world.config, 2)
    world.reset(scene)
    model = world.model
    world.reset(dataclasses.replace(draw_scene(world.config, 5), geometry=scene.geometry))
    assert world.model is model
    world.reset(draw_scene(world.config, 5))
    assert world.model is not model


def test_the_base_is_through_only_past_the_wall_s_own_depth(world):
    deep = DoorGeometry(frame_depth=0.25)
    _set_door(world, deep, door_angle=1.5, handle_angle=0.0)
    base_x, _, base_yaw = (world.model.jnt_qposadr[world.model.joint(j).id] for j in names.BASE_JOINTS)
    world.data.qpos[base_yaw] = 0.0  # facing through: the chassis reaches 0.28 m ahead of its centre
    world.data.qpos[base_x] = 0.12 + 0.05 + 0.28 + 0.05  # past the paper's wall, not this one
    assert not world.base_through_doorway()
    world.data.qpos[base_x] = 0.25 + 0.05 + 0.28 + 0.01
    assert world.base_through_doorway()


def test_the_expert_s_places_move_with_the_door_and_stay_exact_for_the_paper_s():
    config = ExpertConfig()
    assert fit_to_door(config, PAPER_DOOR) == config
    wide = DoorGeometry(leaf_width=1.0, handle_height=1.1, lever_length=0.15, frame_depth=0.2)
    fitted, s = fit_to_door(config, wide).stages, config.stages
    assert fitted.grasp_base_y == pytest.approx(s.grasp_base_y - 0.015)  # half the lever's 3 cm to the right
    # the room beside the base, 0.12 m on the hinge side and 0.28 m on the other for the paper's
    # 0.90 m doorway, grows to 0.135 and 0.315 m on this 0.96 m one
    assert fitted.doorway_y == pytest.approx(s.doorway_y + 0.4 * 0.03)
    assert fitted.exit_base_x == pytest.approx(s.exit_base_x + 0.08)
    assert (fitted.lift, fitted.brace_height) == (pytest.approx(s.lift + 0.1), pytest.approx(s.brace_height + 0.1))
    assert fitted.left_lever_along == pytest.approx(s.left_lever_along + 0.02)


@pytest.mark.parametrize(
    "geometry",
    [DoorGeometry(0.80, 1.10, 0.11, 0.20, "left"), DoorGeometry(1.00, 0.95, 0.15, 0.10, "right")],
    ids=["narrow-high-short-deep-left", "wide-low-long-thin-right"],
)
def test_the_expert_passes_doors_at_the_ends_of_the_varied_ranges_on_either_hinge_side(geometry):
    """Fixed shapes at the corners of ``varied`` on a scene seed outside ``TUNING_SEEDS``."""
    fields = ("leaf_width", "handle_height", "lever_length", "frame_depth", "hinge_side")
    shape = [f"geometry.{name}={getattr(geometry, name)}" for name in fields]
    runner = EpisodeRunner(load_sim_config("paper", SMALL_IMAGES + shape))
    episode = runner.run("paper", "nominal", 13, 0, render=False)
    runner.close()
    assert episode.meta.scene["geometry"] == dataclasses.asdict(geometry)
    assert episode.meta.success, episode.meta.failure


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("randomization.geometry.leaf_width=[0.6, 1.0]", "config key 'randomization.geometry.leaf_width': a 0.6 m leaf leaves a 0.56 m doorway, narrower than the 0.70 m"),
        ("geometry.leaf_width=0.7", "config key 'geometry.leaf_width': a 0.7 m leaf leaves a 0.66 m doorway"),
        ("randomization.geometry.leaf_width=[0.9, 1.2]", "config key 'randomization.geometry.leaf_width': a 1.2 m leaf is wider than the 1.1 m"),
        ("randomization.geometry.handle_height=[0.95, 1.3]", "config key 'randomization.geometry.handle_height': 0.95 .. 1.3 m lies outside the 0.85 .. 1.2 m"),
        ("geometry.lever_length=0.05", "config key 'geometry.lever_length': 0.05 m lies outside the 0.11 .. 0.18 m the robot is built for"),
        ("randomization.geometry.frame_depth=[0.2, 0.1]", "config key 'randomization.geometry.frame_depth': the low end 0.2 exceeds the high end 0.1"),
        ("randomization.geometry.hinge_sides=[]", "config key 'randomization.geometry.hinge_sides': name at least one of"),
        ("randomization.geometry.hinge_sides=[top]", "config key 'randomization.geometry.hinge_sides[0]': 'top' is not one of 'left', 'right'"),
        ("geometry.hinge_side=middle", "config key 'geometry.hinge_side': 'middle' is not one of 'left', 'right'"),
    ],
)  # fmt: skip
def test_a_door_the_robot_cannot_work_is_refused_naming_the_key(override, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_sim_config("varied", [override])
