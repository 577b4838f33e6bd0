"""Scenes drawn from the seed: presets, ranges, scenarios, and their effect on the model."""

from __future__ import annotations

import colorsys
import dataclasses
import json
import math

import numpy as np
import pytest

from doorpass.config import available_presets
from doorpass.layout import PRIVILEGED_NAMES, index
from doorpass.sim import DoorWorld, draw_scene, load_sim_config, names


@pytest.fixture(scope="module")
def paper():
    return load_sim_config("paper")


def test_presets_paper_wide_and_none_exist_and_load():
    assert {"paper", "wide", "none"} <= set(available_presets("sim"))
    paper, wide = load_sim_config("paper"), load_sim_config("wide")
    assert paper.start.lateral == 0.90 and paper.start.lateral_jitter == 0.03
    assert paper.start.longitudinal_jitter == 0.03 and paper.start.yaw_jitter == 1.00
    assert paper.control.control_hz == 10.0 and (paper.images.height, paper.images.width) == (180, 240)
    lo, hi = paper.randomization.door_physics.mass
    wide_lo, wide_hi = wide.randomization.door_physics.mass
    assert wide_lo < lo and wide_hi > hi
    assert wide.start.lateral_jitter > paper.start.lateral_jitter


def test_paper_start_pose_stays_within_the_papers_ranges(paper):
    scenes = [draw_scene(paper, seed) for seed in range(200)]
    lateral = np.array([-s.start_x for s in scenes])
    longitudinal = np.array([s.start_y for s in scenes])
    yaw = np.array([s.start_yaw for s in scenes])
    assert np.all(np.abs(lateral - 0.90) <= 0.03) and np.ptp(lateral) > 0.04
    assert np.all(np.abs(longitudinal) <= 0.03) and np.ptp(longitudinal) > 0.04
    assert np.all(np.abs(yaw) <= 1.0) and np.ptp(yaw) > 1.5


def test_none_preset_gives_the_nominal_scene_for_every_seed():
    config = load_sim_config("none")
    a, b = draw_scene(config, 1), draw_scene(config, 99)
    assert dataclasses.replace(a, seed=0) == dataclasses.replace(b, seed=0)
    assert a.start_x == -0.90 and a.start_y == 0.0 and a.start_yaw == 0.0
    assert a.door_mass == config.door.mass and a.hinge_damping == config.door.hinge_damping


def test_demo_preset_is_the_papers_scene_from_the_nominal_start_pose(paper):
    demo = load_sim_config("demo")
    for seed in (4, 71):
        drawn, papers = draw_scene(demo, seed), draw_scene(paper, seed)
        assert (drawn.start_x, drawn.start_y, drawn.start_yaw) == (-0.90, 0.0, 0.0)
        assert (papers.start_y, papers.start_yaw) != (0.0, 0.0)
        start = {"start_x": 0.0, "start_y": 0.0, "start_yaw": 0.0}
        assert dataclasses.replace(drawn, **start) == dataclasses.replace(papers, **start)


def test_everything_randomized_varies_with_the_seed_and_is_json_ready(paper):
    scenes = [draw_scene(paper, seed) for seed in range(50)]
    for field in ("door_mass", "hinge_damping", "hinge_stiffness", "hinge_frictionloss", "ambient"):
        values = [getattr(s, field) for s in scenes]
        assert len(set(values)) == len(values), field
    for field in ("door_rgb", "handle_rgb", "frame_rgb", "wall_rgb", "floor_rgb"):
        assert len({getattr(s, field) for s in scenes}) == len(scenes), field
    counts = {len(s.lights) for s in scenes}
    assert counts == {1, 2, 3}
    text = json.dumps(scenes[0].to_json())
    assert json.loads(text)["seed"] == 0


def _hsv(rgb):
    return colorsys.rgb_to_hsv(*rgb)


def test_unseen_colors_scenario_paints_the_door_outside_the_training_ranges(paper):
    training = paper.randomization.appearance.door
    for seed in range(30):
        scene = draw_scene(paper, seed, "unseen_colors")
        hue, saturation, _ = _hsv(scene.door_rgb)
        inside = all(lo - 1e-6 <= v <= hi + 1e-6 for v, (lo, hi) in zip((hue, saturation), training[:2]))
        assert not inside
        nominal = draw_scene(paper, seed, "nominal")
        assert (scene.start_x, scene.lights) == (nominal.start_x, nominal.lights)  # only colours change


def test_disturbance_scenario_draws_a_push_in_its_ranges(paper):
    pushes = [draw_scene(paper, seed, "disturbance").push for seed in range(50)]
    assert all(p is not None for p in pushes)
    times = [p.time for p in pushes]
    forces = [p.force for p in pushes]
    assert min(times) >= paper.disturbance.time[0] and max(times) <= paper.disturbance.time[1]
    assert min(forces) >= paper.disturbance.force[0] and max(forces) <= paper.disturbance.force[1]
    assert len(set(times)) == len(times)
    assert draw_scene(paper, 3, "nominal").push is None


def test_world_applies_the_scene_to_the_model(paper):
    world = DoorWorld(paper)
    scene = draw_scene(paper, 11)
    world.reset(scene)
    m = world.model
    leaf = m.body(names.DOOR_BODY).id
    hinge = m.joint(names.DOOR_HINGE_JOINT).id
    assert m.body_mass[leaf] == pytest.approx(scene.door_mass)
    assert m.dof_damping[m.jnt_dofadr[hinge]] == pytest.approx(scene.hinge_damping)
    assert m.jnt_stiffness[hinge] == pytest.approx(scene.hinge_stiffness)
    assert np.allclose(m.geom_rgba[m.geom(names.DOOR_LEAF_GEOM).id, :3], scene.door_rgb)
    active = [bool(m.light_active[m.light(n).id]) for n in names.LIGHTS]
    assert sum(active) == len(scene.lights)
    x, y, yaw = (world.privileged()[index(PRIVILEGED_NAMES, n)] for n in ("base_x", "base_y", "base_yaw"))
    assert (x, y, yaw) == pytest.approx((scene.start_x, scene.start_y, scene.start_yaw), abs=1e-6)
    assert world.latched() and world.door_angle() == pytest.approx(0.0, abs=1e-6)
    world.close()


def test_disturbance_push_shuts_an_opened_door(paper):
    config = load_sim_config("none", ["disturbance.time=[0.2, 0.2]", "disturbance.force=[60.0, 60.0]"])
    world = DoorWorld(config)

    def door_after_one_second(scenario: str) -> tuple[float, float | None]:
        scene = dataclasses.replace(draw_scene(config, 0, scenario), start_x=-3.0)
        world.reset(scene)
        m, d = world.model, world.data
        d.eq_active[m.equality(names.LATCH_EQUALITY).id] = 0
        d.qpos[m.jnt_qposadr[m.joint(names.DOOR_HINGE_JOINT).id]] = math.radians(70)
        world.apply_action(world.hold_action())
        for _ in range(10):
            world.step()
        return world.door_angle(), world.stats.push_started

    pushed, started = door_after_one_second("disturbance")
    calm, not_started = door_after_one_second("nominal")
    assert started is not None and started == pytest.approx(0.2, abs=0.01)
    assert not_started is None
    assert pushed < calm - 0.2
    world.close()


def test_shadow_option_builds_and_renders():
    config = load_sim_config("paper", ["shadows=true"])
    world = DoorWorld(config)
    world.reset(draw_scene(config, 0))
    assert world.model.light_castshadow[world.model.light(names.LIGHTS[0]).id]
    image = world.render("head")
    assert image.shape == (180, 240, 3) and image.std() > 1.0
    world.close()


def test_lighting_of_the_scene_reaches_the_rendered_images():
    config = load_sim_config("none")
    world = DoorWorld(config)
    scene = draw_scene(config, 0)
    brightness = {}
    for label, variant in {
        "dim": dataclasses.replace(scene, ambient=0.1, lights=scene.lights[:1]),
        "ambient": dataclasses.replace(scene, ambient=0.5, lights=scene.lights[:1]),
        "two lights": dataclasses.replace(scene, ambient=0.1),
    }.items():
        world.reset(variant)
        brightness[label] = float(world.render("head").mean())
    assert brightness["ambient"] > brightness["dim"] + 10
    assert brightness["two lights"] > brightness["dim"] + 2
    world.close()
