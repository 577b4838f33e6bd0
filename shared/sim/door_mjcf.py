"""MJCF of the wall, doorway frame, door leaf, lever handle and latch.

World frame: the wall's robot-side face is the plane x = 0, the robot starts at x < 0 and must end
on the far side (x > WALL_THICKNESS). The leaf hangs on the robot-side face, overlapping the opening
like a door on its stop, and swings toward the robot (a pull door) about a vertical hinge on the
robot's left (y > 0) when it faces the door. Jambs and head sit inside the wall's thickness, out of
the leaf's swept volume. The module's lengths are in m, its masses in kg.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from doorpass.sim import names
from doorpass.sim.mjcf_text import numbers
from doorpass.sim.scene import NOMINAL_COLORS

if TYPE_CHECKING:
    from doorpass.sim.config import DoorConfig

WALL_THICKNESS = 0.12
WALL_HEIGHT = 2.6
WALL_HALF_LENGTH = 3.0
OPENING_HALF_WIDTH = 0.45
"""Clear doorway half width between the jambs, m (0.90 m opening)."""
OPENING_HEIGHT = 2.05
JAMB_WIDTH = 0.03
LEAF_HALF_WIDTH = 0.47
LEAF_THICKNESS = 0.04
LEAF_BOTTOM = 0.01
LEAF_TOP = 2.08
LEAF_GAP = 0.005
"""Gap between the shut leaf's back face and the wall, m."""
HINGE_Y = LEAF_HALF_WIDTH + 0.005
HANDLE_HEIGHT = 1.0
HANDLE_FROM_EDGE = 0.08
"""Lever pivot distance from the leaf's free edge, m."""
HANDLE_STANDOFF = 0.065
"""Lever axis distance in front of the leaf's robot-side face, m."""
LEVER_LENGTH = 0.13
LEVER_RADIUS = 0.011
GRIP_FROM_PIVOT = 0.085
"""Grip point along the lever from its pivot, m."""
HANDLE_MASS = 0.2


def wall_xml() -> str:
    """Static wall with a doorway, frame jambs and head, all inside the wall's thickness."""
    t, h = WALL_THICKNESS, WALL_HEIGHT
    side_len = WALL_HALF_LENGTH - OPENING_HALF_WIDTH - JAMB_WIDTH
    side_y = OPENING_HALF_WIDTH + JAMB_WIDTH + side_len / 2
    head_h = h - OPENING_HEIGHT - JAMB_WIDTH
    jamb_y = OPENING_HALF_WIDTH + JAMB_WIDTH / 2
    return (
        f'<body name="{names.WALL_BODY}">'
        f'<geom name="{names.WALL_GEOMS[0]}" class="wall" type="box" size="{numbers((t / 2, side_len / 2, h / 2))}" pos="{numbers((t / 2, side_y, h / 2))}"/>'
        f'<geom name="{names.WALL_GEOMS[1]}" class="wall" type="box" size="{numbers((t / 2, side_len / 2, h / 2))}" pos="{numbers((t / 2, -side_y, h / 2))}"/>'
        f'<geom name="{names.WALL_GEOMS[2]}" class="wall" type="box" size="{numbers((t / 2, OPENING_HALF_WIDTH + JAMB_WIDTH, head_h / 2))}" '
        f'pos="{numbers((t / 2, 0, OPENING_HEIGHT + JAMB_WIDTH + head_h / 2))}"/>'
        f'<geom name="{names.FRAME_GEOMS[0]}" class="frame" type="box" size="{numbers((t / 2 + 0.002, JAMB_WIDTH / 2, OPENING_HEIGHT / 2))}" pos="{numbers((t / 2, jamb_y, OPENING_HEIGHT / 2))}"/>'
        f'<geom name="{names.FRAME_GEOMS[1]}" class="frame" type="box" size="{numbers((t / 2 + 0.002, JAMB_WIDTH / 2, OPENING_HEIGHT / 2))}" pos="{numbers((t / 2, -jamb_y, OPENING_HEIGHT / 2))}"/>'
        f'<geom name="{names.FRAME_GEOMS[2]}" class="frame" type="box" size="{numbers((t / 2 + 0.002, OPENING_HALF_WIDTH + JAMB_WIDTH, JAMB_WIDTH / 2))}" '
        f'pos="{numbers((t / 2, 0, OPENING_HEIGHT + JAMB_WIDTH / 2))}"/>'
        f'<site name="{names.DOORWAY_SITE}" type="box" pos="{numbers((t / 2, 0, OPENING_HEIGHT / 2))}" '
        f'size="{numbers((t / 2, OPENING_HALF_WIDTH, OPENING_HEIGHT / 2))}" rgba="0 1 0 0" group="4"/>'
        f'<site name="{names.DOOR_HINGE_SITE}" pos="{numbers((-LEAF_GAP, HINGE_Y, HANDLE_HEIGHT))}" '
        f'zaxis="0 0 -1" size="0.01" group="4"/>'
        "</body>"
    )


def door_xml(door: DoorConfig) -> str:
    """The leaf on its hinge, the lever handle on the leaf; physics values from ``door``."""
    half_h = (LEAF_TOP - LEAF_BOTTOM) / 2
    # Leaf body frame: on the hinge axis at floor level, axes parallel to the world's when shut.
    leaf_centre = (-LEAF_THICKNESS / 2, -HINGE_Y, LEAF_BOTTOM + half_h)
    face_x = -LEAF_THICKNESS
    pivot = (face_x - HANDLE_STANDOFF, -LEAF_HALF_WIDTH - HINGE_Y + HANDLE_FROM_EDGE, HANDLE_HEIGHT)
    width = 2 * LEAF_HALF_WIDTH
    inertia_z = door.mass * (width**2 + LEAF_THICKNESS**2) / 12
    inertia_x = door.mass * ((2 * half_h) ** 2 + LEAF_THICKNESS**2) / 12
    inertia_y = door.mass * ((2 * half_h) ** 2 + width**2) / 12
    edge = (face_x, -HINGE_Y - LEAF_HALF_WIDTH, HANDLE_HEIGHT)
    return (
        f'<body name="{names.DOOR_BODY}" pos="{numbers((-LEAF_GAP, HINGE_Y, 0))}">'
        f'<inertial pos="{numbers(leaf_centre)}" mass="{door.mass}" diaginertia="{numbers((inertia_x, inertia_y, inertia_z))}"/>'
        f'<joint name="{names.DOOR_HINGE_JOINT}" type="hinge" axis="0 0 -1" range="0 {door.hinge_range}" '
        f'stiffness="{door.hinge_stiffness}" springref="{door.hinge_springref}" damping="{door.hinge_damping}" '
        f'frictionloss="{door.hinge_frictionloss}" armature="0.05"/>'
        f'<geom name="{names.DOOR_LEAF_GEOM}" class="door" type="box" size="{numbers((LEAF_THICKNESS / 2, LEAF_HALF_WIDTH, half_h))}" pos="{numbers(leaf_centre)}"/>'
        f'<geom name="{names.KICKPLATE_GEOM}" class="door_trim" type="box" size="{numbers((0.002, LEAF_HALF_WIDTH - 0.03, 0.12))}" pos="{numbers((face_x - 0.002, -HINGE_Y, 0.16))}"/>'
        f'<geom name="{names.ROSE_GEOM}" class="handle" type="cylinder" size="0.028 0.008" pos="{numbers((face_x - 0.008, pivot[1], pivot[2]))}" euler="0 1.570796 0"/>'
        f'<geom name="{names.SPINDLE_GEOM}" class="handle" type="capsule" fromto="{numbers((face_x - 0.01, pivot[1], pivot[2], pivot[0], pivot[1], pivot[2]))}" size="0.009"/>'
        f'<site name="{names.DOOR_EDGE_SITE}" pos="{numbers(edge)}" size="0.01" group="4"/>'
        f'<body name="{names.HANDLE_BODY}" pos="{numbers(pivot)}">'
        f'<inertial pos="0 {LEVER_LENGTH / 2} 0" mass="{HANDLE_MASS}" diaginertia="{numbers((HANDLE_MASS * LEVER_LENGTH**2 / 3, 1e-4, HANDLE_MASS * LEVER_LENGTH**2 / 3))}"/>'
        f'<joint name="{names.HANDLE_JOINT}" type="hinge" axis="1 0 0" range="{numbers(door.handle_range)}" '
        f'stiffness="{door.handle_stiffness}" springref="{door.handle_springref}" damping="{door.handle_damping}"/>'
        f'<geom name="{names.HANDLE_GEOM}" class="handle" type="capsule" fromto="0 0 0 0 {LEVER_LENGTH} 0" size="{LEVER_RADIUS}"/>'
        f'<geom name="{names.HANDLE_HUB_GEOM}" class="handle" type="sphere" size="0.016"/>'
        f'<site name="{names.HANDLE_GRIP_SITE}" pos="0 {GRIP_FROM_PIVOT} 0" xyaxes="0 1 0 0 0 1" size="0.008" group="4"/>'
        "</body>"
        "</body>"
    )


def latch_xml() -> str:
    """The latch: an equality holding the hinge at 0, switched by the world through ``eq_active``."""
    return (
        f'<joint name="{names.LATCH_EQUALITY}" joint1="{names.DOOR_HINGE_JOINT}" polycoef="0 0 0 0 0" '
        'solref="0.005 1" solimp="0.95 0.99 0.001"/>'
    )


def door_defaults_xml() -> str:
    """Default classes ``wall``, ``frame``, ``door``, ``door_trim``, ``handle`` (nominal colours)."""
    rgba = {key: numbers((*rgb, 1.0)) for key, rgb in NOMINAL_COLORS.items()}
    return (
        f'<default class="wall"><geom rgba="{rgba["wall"]}" contype="1" conaffinity="1"/></default>'
        f'<default class="frame"><geom rgba="{rgba["frame"]}" contype="1" conaffinity="1"/></default>'
        f'<default class="door"><geom rgba="{rgba["door"]}" contype="1" conaffinity="1" friction="0.6"/></default>'
        '<default class="door_trim"><geom rgba="0.7 0.7 0.7 1" contype="0" conaffinity="0" density="0"/></default>'
        f'<default class="handle"><geom rgba="{rgba["handle"]}" contype="1" conaffinity="1" condim="4" '
        'friction="1.0 0.02 0.001" density="0"/></default>'
    )
