"""The whole model, built as an ``MjSpec``: its settings (compiler, physics options, rendering
quality, the floor's material) from a short MJCF text, then the floor, lights and overview camera,
the wall, door and latch (:mod:`doorpass.sim.door_spec`) and the robot
(:mod:`doorpass.sim.robot_spec`), compiled.

Rendering runs on the CPU (Mesa llvmpipe), where the cost is geometry and fragments: no
multisampling (``offsamples=0``), coarse tessellation of curved primitives and a coarse floor grid
(its third size) keep a 180x240 frame near 1-2 ms.
"""

from __future__ import annotations

import mujoco
import numpy as np

from doorpass.sim import names
from doorpass.sim.config import SimConfig
from doorpass.sim.door_geometry import DoorGeometry
from doorpass.sim.door_spec import add_door, add_latch, add_wall
from doorpass.sim.robot_spec import add_robot
from doorpass.sim.scene import NOMINAL_COLORS

NOSLIP_ITERATIONS = 10
"""Iterations of MuJoCo's no-slip solver after the main one. MuJoCo's soft contacts otherwise creep
under a steady tangential load: a lever held by the pads while a closer pulls the door back slid
out of them at about 8 mm/s, well inside the friction cone."""
OVERVIEW_POS = (-2.3, -1.9, 2.3)
OVERVIEW_TARGET = (-0.3, 0.1, 0.8)


def _look_at_xyaxes(pos: tuple[float, ...], target: tuple[float, ...]) -> tuple[float, ...]:
    """``xyaxes`` (6,) of a camera at ``pos`` looking at ``target`` with world z up."""
    forward = np.subtract(target, pos, dtype=float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return (*right, *up)


def compile_scene(config: SimConfig, geometry: DoorGeometry) -> mujoco.MjModel:
    """The world's model for ``config`` with the door ``geometry``, in the nominal appearance and
    door physics (a scene's draw edits the model)."""
    spec = mujoco.MjSpec.from_string(_settings_xml(config))
    _add_stage(spec, config)
    add_wall(spec, geometry)
    add_door(spec, config.door, geometry)
    add_latch(spec)
    add_robot(spec)
    return spec.compile()


def _add_stage(spec: mujoco.MjSpec, config: SimConfig) -> None:
    """The floor, the lights (switched and placed per scene by the appearance) and the overview camera."""
    world = spec.worldbody
    world.add_geom(
        name=names.FLOOR_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE, size=(6, 6, 2), material="floor",
        rgba=(*NOMINAL_COLORS["floor"], 1.0), contype=1, conaffinity=1,
    )  # fmt: skip
    for i, name in enumerate(names.LIGHTS):
        world.add_light(
            name=name, type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=config.shadows and i == 0,
            pos=(0, 0, 4), dir=(0.3, 0.2, -1), diffuse=(0.6, 0.6, 0.6), specular=(0.1, 0.1, 0.1),
        )  # fmt: skip
    camera = world.add_camera(name=names.OVERVIEW_CAMERA, pos=OVERVIEW_POS, fovy=60)
    camera.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    camera.alt.xyaxes = _look_at_xyaxes(OVERVIEW_POS, OVERVIEW_TARGET)


def _settings_xml(config: SimConfig) -> str:
    """MJCF text of the model's settings: compiler, physics options, rendering, the floor's material."""
    images = config.images
    return f"""
<mujoco model="doorpass">
  <compiler angle="radian" eulerseq="XYZ" autolimits="true"/>
  <option timestep="{config.control.physics_dt}" integrator="implicitfast" cone="elliptic" impratio="5"
          noslip_iterations="{NOSLIP_ITERATIONS}" gravity="0 0 -9.81"/>
  <visual>
    <quality offsamples="0" shadowsize="512" numslices="12" numstacks="6" numquads="1"/>
    <global offwidth="{max(images.width, images.video_width)}" offheight="{max(images.height, images.video_height)}"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0 0 0" specular="0 0 0"/>
    <map znear="0.01"/>
  </visual>
  <asset>
    <texture name="floor_checker" type="2d" builtin="checker" rgb1="1 1 1" rgb2="0.75 0.75 0.75" width="64" height="64"/>
    <material name="floor" texture="floor_checker" texrepeat="8 8" reflectance="0"/>
  </asset>
</mujoco>
"""
