"""Stable names of the model's joints, actuators, sites, bodies and cameras.

The expert (IK targets, MPC state), the tests and the docs address the model through these names;
``docs/robot-interface.md`` lists them with their frames and units. They do not change.
"""

from __future__ import annotations

from doorpass.layout import ARM_JOINTS, ARMS

# Robot: base, lift, arms, grippers.
BASE_BODY = "base"
BASE_JOINTS: tuple[str, ...] = ("base_x", "base_y", "base_yaw")
"""Planar joints of the base: world x (m), world y (m), yaw about world z (rad)."""
BASE_SITE = "base_centre"
"""Site at the base's centre on the floor; x forward, y left, z up."""
BASE_ACTUATORS: tuple[str, ...] = ("base_forward", "base_lateral", "base_turn")
"""Velocity servos along the base's forward axis, its lateral axis (always commanded 0) and yaw."""
BASE_GEOM = "base_chassis"
COLUMN_GEOM = "column"
"""The fixed torso column on the chassis."""
TORSO_BODY = "torso"
TORSO_GEOMS: tuple[str, ...] = ("torso_back", "torso_chest", "neck", "head", "head_camera_mount")
"""Geoms of the lifting torso: back, chest (the arm mounts), neck, head and the head camera's mount."""
LIFT_JOINT = "lift"
"""Prismatic torso joint, metres above its lowest position."""
LIFT_ACTUATOR = "lift"


def arm_joints(arm: str) -> tuple[str, ...]:
    """Joint names of one arm, shoulder to flange, e.g. ``left_arm_j1`` .. ``left_arm_j6``."""
    _check_arm(arm)
    return tuple(f"{arm}_arm_j{i}" for i in range(1, ARM_JOINTS + 1))


def arm_actuators(arm: str) -> tuple[str, ...]:
    """Position servos of one arm; named like the joints they drive."""
    return arm_joints(arm)


def arm_bodies(arm: str) -> tuple[str, ...]:
    """Link bodies of one arm (link1 .. link6), then the gripper palm and the two fingers."""
    _check_arm(arm)
    links = tuple(f"{arm}_arm_link{i}" for i in range(1, ARM_JOINTS + 1))
    return links + (gripper_body(arm),) + finger_bodies(arm)


def arm_base_body(arm: str) -> str:
    """The fixed mount of an arm on the torso (its URDF ``base_link``)."""
    _check_arm(arm)
    return f"{arm}_arm_base"


def arm_base_column_geom(arm: str) -> str:
    """The column geom of an arm's mount (the mount's own geom is named like its body)."""
    return f"{arm_base_body(arm)}_column"


def gripper_body(arm: str) -> str:
    _check_arm(arm)
    return f"{arm}_gripper"


def flange_geom(arm: str) -> str:
    return f"{gripper_body(arm)}_flange"


def palm_geom(arm: str) -> str:
    return f"{gripper_body(arm)}_palm"


def finger_joints(arm: str) -> tuple[str, str]:
    """The two finger slides of a gripper, metres of opening each (0 = closed)."""
    _check_arm(arm)
    return (f"{arm}_finger_a", f"{arm}_finger_b")


def gripper_actuator(arm: str) -> str:
    """Position servo of a gripper's opening (drives ``finger_a``; ``finger_b`` follows)."""
    _check_arm(arm)
    return f"{arm}_gripper"


def finger_coupling(arm: str) -> str:
    """Joint equality that makes ``finger_b`` mirror ``finger_a`` (the gripper's linkage)."""
    _check_arm(arm)
    return f"{arm}_finger_coupling"


def finger_bodies(arm: str) -> tuple[str, str]:
    return finger_joints(arm)


def pad_geoms(arm: str) -> tuple[str, str]:
    """The finger pads of a gripper, one per finger body."""
    return tuple(f"{finger}_pad" for finger in finger_bodies(arm))  # type: ignore[return-value]


def tcp_site(arm: str) -> str:
    """Tool-centre site between the finger pads: z = approach, y = closing direction."""
    _check_arm(arm)
    return f"{arm}_tcp"


def wrist_camera(arm: str) -> str:
    _check_arm(arm)
    return f"{arm}_wrist"


HEAD_CAMERA = "head"
"""Observation cameras are ``doorpass.layout.CAMERAS``: ``head`` and the two wrist cameras."""
OVERVIEW_CAMERA = "overview"
"""Third-person camera for videos; never part of an observation."""

# Door, handle, latch, wall.
DOOR_BODY = "door_leaf"
DOOR_HINGE_JOINT = "door_hinge"
"""Hinge angle, rad, 0 = shut, positive = open toward the robot (range 0 .. 1.75)."""
DOOR_HINGE_SITE = "door_hinge_axis"
"""Site on the hinge axis at handle height; its z axis is the opening axis (world -z)."""
DOOR_EDGE_SITE = "door_edge"
"""Site on the leaf's free (handle-side) edge, robot-side face, at handle height."""
DOOR_LEAF_GEOM = "door_leaf"
HANDLE_BODY = "door_handle"
HANDLE_JOINT = "door_handle"
"""Lever angle, rad, 0 = rest, negative = pressed down (range -1 .. 0)."""
HANDLE_GRIP_SITE = "handle_grip"
"""Grip point on the lever; a TCP frame aligned with this frame holds the lever between the pads."""
HANDLE_GEOM = "door_handle_lever"
HANDLE_HUB_GEOM = "door_handle_hub"
ROSE_GEOM = "door_rose"
"""The round plate around the lever's spindle on the leaf."""
SPINDLE_GEOM = "door_spindle"
HANDLE_GEOMS: tuple[str, ...] = (HANDLE_GEOM, HANDLE_HUB_GEOM, ROSE_GEOM, SPINDLE_GEOM)
"""Every geom drawn in the handle's colour: the lever, its hub, the rose and the spindle."""
KICKPLATE_GEOM = "door_kickplate"
"""Visual trim at the leaf's foot; it collides with nothing."""
LATCH_EQUALITY = "door_latch"
"""Joint equality holding the hinge at 0 while the latch is engaged (``data.eq_active``)."""
DOORWAY_SITE = "doorway"
"""Site at the centre of the doorway opening, box-shaped: its size is the opening's half extents."""
WALL_BODY = "wall"
WALL_GEOMS: tuple[str, ...] = ("wall_left", "wall_right", "wall_top")
"""The wall beside the doorway (hinge side, handle side) and above it."""
FRAME_GEOMS: tuple[str, ...] = ("frame_left", "frame_right", "frame_head")
"""The doorway's jambs (hinge side, handle side) and head, inside the wall's thickness."""
FLOOR_GEOM = "floor"

LIGHTS: tuple[str, ...] = ("light0", "light1", "light2")
"""Directional scene lights; randomization switches some off and sets direction and colour."""


def _check_arm(arm: str) -> None:
    if arm not in ARMS:
        raise ValueError(f"arm must be one of {ARMS}, got {arm!r}")
