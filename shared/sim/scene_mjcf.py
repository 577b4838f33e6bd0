"""The whole MJCF: options, rendering quality, floor, lights, cameras, robot, wall and door.

Rendering runs on the CPU (Mesa llvmpipe), where the cost is geometry and fragments: no
multisampling (``offsamples=0``), coarse tessellation of curved primitives and a coarse floor grid
(its third size) keep a 180x240 frame near 1-2 ms.
"""

from __future__ import annotations

import numpy as np

from doorpass.sim import names
from doorpass.sim.config import SimConfig
from doorpass.sim.door_mjcf import door_defaults_xml, door_xml, latch_xml, wall_xml
from doorpass.sim.mjcf_text import numbers
from doorpass.sim.robot_mjcf import (
    robot_actuator_xml,
    robot_body_xml,
    robot_contact_xml,
    robot_defaults_xml,
    robot_equality_xml,
)
from doorpass.sim.scene import NOMINAL_COLORS

OVERVIEW_POS = (-2.3, -1.9, 2.3)
OVERVIEW_TARGET = (-0.3, 0.1, 0.8)


def _look_at_xyaxes(pos, target) -> str:
    """MJCF ``xyaxes`` of a camera at ``pos`` looking at ``target`` with world z up."""
    forward = np.subtract(target, pos, dtype=float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return " ".join(f"{v:.5f}" for v in (*right, *up))


def scene_xml(config: SimConfig) -> str:
    """MJCF text of the world for ``config`` (nominal appearance; randomization edits the model)."""
    images = config.images
    offwidth = max(images.width, images.video_width)
    offheight = max(images.height, images.video_height)
    lights = "".join(
        f'<light name="{name}" directional="true" castshadow="{"true" if config.shadows and i == 0 else "false"}" '
        f'pos="0 0 4" dir="0.3 0.2 -1" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>'
        for i, name in enumerate(names.LIGHTS)
    )
    return f"""
<mujoco model="doorpass">
  <compiler angle="radian" eulerseq="XYZ" autolimits="true"/>
  <option timestep="{config.control.physics_dt}" integrator="implicitfast" cone="elliptic" impratio="5"
          gravity="0 0 -9.81"/>
  <visual>
    <quality offsamples="0" shadowsize="512" numslices="12" numstacks="6" numquads="1"/>
    <global offwidth="{offwidth}" offheight="{offheight}"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0 0 0" specular="0 0 0"/>
    <map znear="0.01"/>
  </visual>
  <asset>
    <texture name="floor_checker" type="2d" builtin="checker" rgb1="1 1 1" rgb2="0.75 0.75 0.75" width="64" height="64"/>
    <material name="floor" texture="floor_checker" texrepeat="8 8" reflectance="0"/>
  </asset>
  <default>
    {robot_defaults_xml()}
    {door_defaults_xml()}
  </default>
  <worldbody>
    <geom name="{names.FLOOR_GEOM}" type="plane" size="6 6 2" material="floor" rgba="{numbers((*NOMINAL_COLORS["floor"], 1.0))}" contype="1" conaffinity="1"/>
    {lights}
    <camera name="{names.OVERVIEW_CAMERA}" pos="{numbers(OVERVIEW_POS)}"
            xyaxes="{_look_at_xyaxes(OVERVIEW_POS, OVERVIEW_TARGET)}" fovy="60"/>
    {wall_xml()}
    {door_xml(config.door)}
    {robot_body_xml()}
  </worldbody>
  <contact>{robot_contact_xml()}</contact>
  <equality>{latch_xml()}{robot_equality_xml()}</equality>
  <actuator>{robot_actuator_xml()}</actuator>
</mujoco>
"""
