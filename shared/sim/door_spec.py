"""The wall, doorway frame, door leaf, lever handle and latch, added to a model's ``MjSpec``.

World frame: the wall's robot-side face is the plane x = 0, the robot starts at x < 0 and must end
on the far side (x > the geometry's ``frame_depth``). The leaf hangs on the robot-side face,
overlapping the opening like a door on its stop, and swings toward the robot (a pull door) about a
vertical hinge on the robot's left (y > 0) as it faces the door, or on its right (y < 0) for a
right-hinged door: the right-hinged door is the mirror image of the left-hinged one in the plane
y = 0, its hinge axis turned over so that a positive angle opens it, as the lever's axis so that
pressing the lever down is a negative angle. Jambs and head sit inside the wall's thickness, out of
the leaf's swept volume. The module's lengths are in m, its masses in kg; the door's shape is a
:class:`doorpass.sim.door_geometry.DoorGeometry`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import mujoco

from doorpass.sim import names
from doorpass.sim.door_geometry import HANDLE_FROM_EDGE, DoorGeometry
from doorpass.sim.scene import NOMINAL_COLORS

if TYPE_CHECKING:
    from doorpass.sim.config import DoorConfig

WALL_HEIGHT = 2.6
WALL_HALF_LENGTH = 3.0
OPENING_HEIGHT = 2.05
JAMB_WIDTH = 0.03
LEAF_THICKNESS = 0.04
LEAF_BOTTOM = 0.01
LEAF_TOP = 2.08
LEAF_GAP = 0.005
"""Gap between the shut leaf's back face and the wall, m."""
HANDLE_STANDOFF = 0.065
"""Lever axis distance in front of the leaf's robot-side face, m."""
LEVER_RADIUS = 0.011
HANDLE_MASS = 0.2
"""Lever mass, kg (for the paper's 0.13 m lever; longer levers weigh in proportion)."""
PAPER_LEVER = 0.13


def _surface(kind: str) -> dict[str, Any]:
    """Geom settings of a surface kind: ``wall``, ``frame``, ``door``, ``door_trim``, ``handle``."""
    solid = {"contype": 1, "conaffinity": 1}
    return {
        "wall": {"rgba": [*NOMINAL_COLORS["wall"], 1.0], **solid},
        "frame": {"rgba": [*NOMINAL_COLORS["frame"], 1.0], **solid},
        "door": {"rgba": [*NOMINAL_COLORS["door"], 1.0], "friction": [0.6, 0.005, 0.0001], **solid},
        "door_trim": {"rgba": [0.7, 0.7, 0.7, 1.0], "contype": 0, "conaffinity": 0, "density": 0.0},
        "handle": {
            "rgba": [*NOMINAL_COLORS["handle"], 1.0], "condim": 4, "friction": [1.0, 0.02, 0.001], "density": 0.0, **solid,
        },
    }[kind]  # fmt: skip


def _box(body: mujoco.MjsBody, name: str, kind: str, half: tuple[float, ...], pos: tuple[float, ...]) -> None:
    body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=half, pos=pos, **_surface(kind))


def add_wall(spec: mujoco.MjSpec, geometry: DoorGeometry) -> None:
    """Static wall with a doorway, frame jambs and head, all inside the wall's thickness."""
    t, h, half = geometry.frame_depth, WALL_HEIGHT, geometry.opening_half_width
    side_len = WALL_HALF_LENGTH - half - JAMB_WIDTH
    side_y = half + JAMB_WIDTH + side_len / 2
    head_h = h - OPENING_HEIGHT - JAMB_WIDTH
    jamb_y = half + JAMB_WIDTH / 2
    across = half + JAMB_WIDTH
    wall = spec.worldbody.add_body(name=names.WALL_BODY)
    _box(wall, names.WALL_GEOMS[0], "wall", (t / 2, side_len / 2, h / 2), (t / 2, side_y, h / 2))
    _box(wall, names.WALL_GEOMS[1], "wall", (t / 2, side_len / 2, h / 2), (t / 2, -side_y, h / 2))
    _box(wall, names.WALL_GEOMS[2], "wall", (t / 2, across, head_h / 2), (t / 2, 0, OPENING_HEIGHT + JAMB_WIDTH + head_h / 2))
    jamb = (t / 2 + 0.002, JAMB_WIDTH / 2, OPENING_HEIGHT / 2)
    _box(wall, names.FRAME_GEOMS[0], "frame", jamb, (t / 2, jamb_y, OPENING_HEIGHT / 2))
    _box(wall, names.FRAME_GEOMS[1], "frame", jamb, (t / 2, -jamb_y, OPENING_HEIGHT / 2))
    head = (t / 2 + 0.002, across, JAMB_WIDTH / 2)
    _box(wall, names.FRAME_GEOMS[2], "frame", head, (t / 2, 0, OPENING_HEIGHT + JAMB_WIDTH / 2))
    wall.add_site(
        name=names.DOORWAY_SITE, type=mujoco.mjtGeom.mjGEOM_BOX, pos=(t / 2, 0, OPENING_HEIGHT / 2),
        size=(t / 2, half, OPENING_HEIGHT / 2), rgba=(0, 1, 0, 0), group=4,
    )  # fmt: skip
    hinge_pos = (-LEAF_GAP, geometry.side * geometry.hinge_offset, geometry.handle_height)
    hinge = wall.add_site(name=names.DOOR_HINGE_SITE, pos=hinge_pos, size=(0.01, 0.005, 0.005), group=4)
    hinge.alt.type = mujoco.mjtOrientation.mjORIENTATION_ZAXIS
    hinge.alt.zaxis = (0, 0, -geometry.side)


def add_door(spec: mujoco.MjSpec, door: DoorConfig, geometry: DoorGeometry) -> None:
    """The leaf on its hinge, the lever handle on the leaf; physics values from ``door``."""
    side, hinge_y = geometry.side, geometry.hinge_offset
    leaf_half = geometry.leaf_width / 2
    half_h = (LEAF_TOP - LEAF_BOTTOM) / 2
    # Leaf body frame: on the hinge axis at floor level, axes parallel to the world's when shut.
    leaf_centre = (-LEAF_THICKNESS / 2, -side * hinge_y, LEAF_BOTTOM + half_h)
    face_x = -LEAF_THICKNESS
    edge_y = -side * (leaf_half + hinge_y)  # the free edge, in the leaf frame
    handle_z = geometry.handle_height
    pivot = (face_x - HANDLE_STANDOFF, edge_y + side * HANDLE_FROM_EDGE, handle_z)
    width = geometry.leaf_width
    leaf = spec.worldbody.add_body(
        name=names.DOOR_BODY, pos=(-LEAF_GAP, side * hinge_y, 0), explicitinertial=True, mass=door.mass, ipos=leaf_centre,
        inertia=(
            door.mass * ((2 * half_h) ** 2 + LEAF_THICKNESS**2) / 12,
            door.mass * ((2 * half_h) ** 2 + width**2) / 12,
            door.mass * (width**2 + LEAF_THICKNESS**2) / 12,
        ),
    )  # fmt: skip
    leaf.add_joint(
        name=names.DOOR_HINGE_JOINT, type=mujoco.mjtJoint.mjJNT_HINGE, axis=(0, 0, -side), range=(0, door.hinge_range),
        stiffness=door.hinge_stiffness, springref=door.hinge_springref, damping=door.hinge_damping,
        frictionloss=door.hinge_frictionloss, armature=0.05,
    )  # fmt: skip
    _box(leaf, names.DOOR_LEAF_GEOM, "door", (LEAF_THICKNESS / 2, leaf_half, half_h), leaf_centre)
    _box(leaf, names.KICKPLATE_GEOM, "door_trim", (0.002, leaf_half - 0.03, 0.12), (face_x - 0.002, -side * hinge_y, 0.16))
    rose = leaf.add_geom(
        name=names.ROSE_GEOM, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=(0.028, 0.008, 0),
        pos=(face_x - 0.008, pivot[1], pivot[2]), **_surface("handle"),
    )  # fmt: skip
    rose.alt.type = mujoco.mjtOrientation.mjORIENTATION_EULER
    rose.alt.euler = (0, math.pi / 2, 0)
    leaf.add_geom(
        name=names.SPINDLE_GEOM, type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=(0.009, 0, 0),
        fromto=(face_x - 0.01, pivot[1], pivot[2], pivot[0], pivot[1], pivot[2]), **_surface("handle"),
    )  # fmt: skip
    leaf.add_site(name=names.DOOR_EDGE_SITE, pos=(face_x, edge_y, handle_z), size=(0.01, 0.005, 0.005), group=4)
    # The lever points from its pivot toward the hinge (+y in the leaf frame of a left-hinged door).
    length = geometry.lever_length
    mass = HANDLE_MASS * (length / PAPER_LEVER)
    lever_inertia = mass * length**2 / 3
    lever = leaf.add_body(
        name=names.HANDLE_BODY, pos=pivot, explicitinertial=True, mass=mass, ipos=(0, side * length / 2, 0),
        inertia=(lever_inertia, 1e-4, lever_inertia),
    )  # fmt: skip
    lever.add_joint(
        name=names.HANDLE_JOINT, type=mujoco.mjtJoint.mjJNT_HINGE, axis=(side, 0, 0), range=door.handle_range,
        stiffness=door.handle_stiffness, springref=door.handle_springref, damping=door.handle_damping,
    )  # fmt: skip
    lever.add_geom(
        name=names.HANDLE_GEOM, type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=(LEVER_RADIUS, 0, 0),
        fromto=(0, 0, 0, 0, side * length, 0), **_surface("handle"),
    )  # fmt: skip
    lever.add_geom(name=names.HANDLE_HUB_GEOM, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=(0.016, 0, 0), **_surface("handle"))
    grip = lever.add_site(
        name=names.HANDLE_GRIP_SITE, pos=(0, side * geometry.grip_from_pivot, 0), size=(0.008, 0.005, 0.005), group=4
    )
    # x along the lever, z into the door: y is up on a left-hinged door, down on a right-hinged one
    grip.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    grip.alt.xyaxes = (0, side, 0, 0, 0, side)


def add_latch(spec: mujoco.MjSpec) -> None:
    """The latch: an equality holding the hinge at 0, switched by the world through ``eq_active``."""
    latch = spec.add_equality(
        name=names.LATCH_EQUALITY, type=mujoco.mjtEq.mjEQ_JOINT, name1=names.DOOR_HINGE_JOINT,
        solref=(0.005, 1), solimp=(0.95, 0.99, 0.001, 0.5, 2),
    )  # fmt: skip
    latch.data[:5] = 0.0
