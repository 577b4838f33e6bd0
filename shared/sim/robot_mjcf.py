"""MJCF of the robot: planar differential-drive base, lift, two RM65 arms with two-finger grippers.

Built from primitives. The arm chain follows RealMan's RM65 URDF (joint origins as URDF xyz / rpy,
every joint about its local z); ``eulerseq="XYZ"`` in the compiler makes ``euler`` read as URDF rpy.
Frames: the base's x is forward, y left, z up; its origin is on the floor under the chassis centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from doorpass.sim import names
from doorpass.sim.mjcf_text import numbers


@dataclass(frozen=True)
class ArmJointSpec:
    """One RM65 joint: its origin in the parent link (URDF), limits and actuator figures."""

    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    limit: float
    """Symmetric range, rad."""
    effort: float
    """Actuator torque limit, N·m."""
    speed: float
    """Joint speed limit, rad/s (enforced on the target by the world)."""
    kp: float
    """Position servo stiffness, N·m/rad."""
    kv: float
    """Position servo's velocity gain, N·m·s/rad (inside the torque limit, so it damps without
    capping speed below the limit; integrated implicitly)."""
    armature: float
    """Reflected rotor inertia, kg·m²."""
    mass: float
    """Mass of the link this joint moves, kg."""


HALF_PI = math.pi / 2

RM65_JOINTS: tuple[ArmJointSpec, ...] = (
    ArmJointSpec((0, 0, 0.2405), (0, 0, 0), 3.1, 60, 3.14, 1200, 60, 0.2, 1.2),
    ArmJointSpec((0, 0, 0), (HALF_PI, -HALF_PI, 0), 2.268, 60, 3.14, 1200, 60, 0.2, 1.6),
    ArmJointSpec((0.256, 0, 0), (0, 0, HALF_PI), 2.355, 30, 3.92, 600, 30, 0.1, 0.8),
    ArmJointSpec((0, -0.21, 0), (HALF_PI, 0, 0), 3.1, 10, 3.92, 150, 6, 0.05, 0.7),
    ArmJointSpec((0, 0, 0), (-HALF_PI, 0, 0), 2.233, 10, 3.92, 150, 6, 0.05, 0.5),
    ArmJointSpec((0, -0.144, 0), (HALF_PI, 0, 0), 6.28, 10, 3.92, 100, 4, 0.05, 0.3),
)
"""RM65 kinematics and limits (RealMan's Apache-2.0 URDF in ``ros2_rm_robot``; docs/robot-interface.md);
gains and masses are this model's choices."""

JOINT_FRICTION_DAMPING = 0.5
"""Passive viscous damping of every arm joint (gearbox losses), N·m·s/rad."""

ARM_LINK_RADII: tuple[float, ...] = (0.045, 0.045, 0.04, 0.035, 0.035, 0.032)
"""Collision capsule radius of each link, m."""

CHASSIS_HALF = (0.28, 0.25, 0.15)
"""Base chassis box half extents (x, y, z), m; it spans 0.05 .. 0.35 m above the floor."""
CHASSIS_LIFT_OFF = 0.05
BASE_MASS = 60.0
COLUMN_TOP = 0.75
"""Height of the fixed torso column's top, where the lift's zero sits, m."""
LIFT_RANGE = (0.0, 0.5)
"""Lift travel, m; the chest (arm mounts) is at COLUMN_TOP + lift."""
LIFT_SPEED = 0.10
"""Lift speed limit, m/s."""
LIFT_FORCE = 1500.0
"""Lift servo force limit, N (the torso's own weight is held by its self-locking screw)."""
ARM_MOUNT_X = 0.14
"""Arm mounts sit this far ahead of the base centre, at the chest's front corners, m."""
ARM_MOUNT_Y = 0.17
"""Lateral offset of each arm mount from the base centre line, m."""
ARM_MOUNT_Z = 0.0
"""Arm mount height relative to the chest (lift body origin), m."""
ARM_MOUNT_YAW = 0.35
"""Each arm's base points forward and this much outward, rad: z of the arm base is horizontal."""
FINGER_TRAVEL = 0.04
"""Opening of each finger from closed to fully open, m."""
FINGER_FORCE = 80.0
"""Force limit of the gripper's servo, N (the squeeze on the pads)."""
FINGER_SPEED = 0.1
"""Finger speed limit, m/s (enforced on the servo target by the world): 0.4 s from open to shut."""
FINGER_KP = 6000.0
"""Gripper servo stiffness, N/m: the squeeze saturates at FINGER_FORCE 13 mm before shut."""
TCP_OFFSET = 0.085
"""Distance from the arm flange to the tool-centre point along the flange z, m."""
HEAD_CAMERA_TILT = 0.55
"""Head camera pitch below horizontal, rad."""

BASE_KV_FORWARD = 6000.0
"""Forward velocity servo gain, N/(m/s): traction of the drive wheels."""
BASE_KV_LATERAL = 20000.0
"""Lateral 'no sideways motion' gain, N/(m/s): the wheels' side grip; slip = push / gain."""
BASE_FORCE = 800.0
"""Force limit of the forward and lateral servos, N: the wheels' friction limit (about 0.8 x the
robot's weight); beyond it the base slides."""
BASE_KV_TURN = 2500.0
"""Turning-rate servo gain, N·m/(rad/s)."""
BASE_TORQUE = 400.0
"""Turning servo torque limit, N·m."""


def _arm_xml(arm: str) -> str:
    side = 1.0 if arm == "left" else -1.0
    joints = names.arm_joints(arm)
    bodies = names.arm_bodies(arm)
    yaw = side * ARM_MOUNT_YAW
    mount = (
        f'<body name="{names.arm_base_body(arm)}" pos="{numbers((ARM_MOUNT_X, side * ARM_MOUNT_Y, ARM_MOUNT_Z))}" '
        f'euler="0 {HALF_PI:.6f} {yaw:.6f}">'
        f'<geom name="{names.arm_base_body(arm)}" class="arm" type="cylinder" size="0.05 0.03" pos="0 0 0.03"/>'
        f'<geom name="{names.arm_base_column_geom(arm)}" class="arm" type="capsule" fromto="0 0 0.06 0 0 0.19" size="0.045"/>'
    )
    xml = [mount]
    for i, (spec, joint, body, radius) in enumerate(zip(RM65_JOINTS, joints, bodies, ARM_LINK_RADII)):
        child = RM65_JOINTS[i + 1].xyz if i + 1 < len(RM65_JOINTS) else (0.0, 0.0, 0.0)
        xml.append(
            f'<body name="{body}" pos="{numbers(spec.xyz)}" euler="{numbers(spec.rpy)}" gravcomp="1">'
            f'<inertial pos="{numbers(tuple(c / 2 for c in child))}" mass="{spec.mass}" '
            f'diaginertia="{numbers((spec.mass * 0.002,) * 3)}"/>'
            f'<joint name="{joint}" range="{-spec.limit} {spec.limit}" damping="{JOINT_FRICTION_DAMPING}" '
            f'armature="{spec.armature}" actuatorgravcomp="true"/>'
        )
        if any(child):
            xml.append(f'<geom name="{body}" class="arm" type="capsule" fromto="0 0 0 {numbers(child)}" size="{radius}"/>')
        else:
            xml.append(f'<geom name="{body}" class="arm" type="sphere" size="{radius}"/>')
    xml.append(_gripper_xml(arm))
    xml.append("</body>" * len(RM65_JOINTS))
    xml.append("</body>")
    return "".join(xml)


def _gripper_xml(arm: str) -> str:
    """Palm on the flange (z = approach), two fingers sliding along the palm's y."""
    finger_a, finger_b = names.finger_joints(arm)
    pad_a, pad_b = names.pad_geoms(arm)
    pad = '<geom name="{}" class="finger" type="box" size="0.012 0.005 0.028" pos="0 0 0.075"/>'
    return (
        f'<body name="{names.gripper_body(arm)}" gravcomp="1">'
        f'<inertial pos="0 0 0.03" mass="0.5" diaginertia="0.0006 0.0006 0.0004"/>'
        f'<geom name="{names.flange_geom(arm)}" class="arm" type="cylinder" size="0.035 0.012" pos="0 0 0.012"/>'
        f'<geom name="{names.palm_geom(arm)}" class="arm" type="box" size="0.02 0.055 0.012" pos="0 0 0.035"/>'
        f'<site name="{names.tcp_site(arm)}" pos="0 0 {TCP_OFFSET}" size="0.008" rgba="1 0 0 0.5" group="4"/>'
        f'<camera name="{names.wrist_camera(arm)}" pos="0.055 0 0.03" xyaxes="0 -1 0 -0.966 0 -0.259" fovy="80"/>'
        f'<body name="{finger_a}" pos="0 0.006 0" gravcomp="1">'
        f'<inertial pos="0 0 0.075" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>'
        f'<joint name="{finger_a}" type="slide" axis="0 1 0" range="0 {FINGER_TRAVEL}" damping="10" armature="0.05"/>'
        + pad.format(pad_a)
        + "</body>"
        f'<body name="{finger_b}" pos="0 -0.006 0" gravcomp="1">'
        f'<inertial pos="0 0 0.075" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>'
        f'<joint name="{finger_b}" type="slide" axis="0 -1 0" range="0 {FINGER_TRAVEL}" damping="10" armature="0.05"/>'
        + pad.format(pad_b)
        + "</body>"
        "</body>"
    )


def robot_body_xml() -> str:
    """The robot's worldbody subtree (base at the world origin; the world places it per episode)."""
    bx, by, bz = CHASSIS_HALF
    tilt = HEAD_CAMERA_TILT
    back, chest, neck, head, mount = names.TORSO_GEOMS
    head_axes = numbers((0, -1, 0, math.sin(tilt), 0, math.cos(tilt)))
    wheels = "".join(
        f'<geom class="visual" type="cylinder" size="0.08 0.03" pos="{x} {y} 0.08" euler="{HALF_PI} 0 0" rgba="0.1 0.1 0.1 1"/>'
        for x, y in ((0.0, by + 0.005), (0.0, -by - 0.005))
    )
    return (
        f'<body name="{names.BASE_BODY}">'
        f'<inertial pos="0 0 0.2" mass="{BASE_MASS}" diaginertia="4 4 5"/>'
        f'<joint name="{names.BASE_JOINTS[0]}" type="slide" axis="1 0 0" damping="0"/>'
        f'<joint name="{names.BASE_JOINTS[1]}" type="slide" axis="0 1 0" damping="0"/>'
        f'<joint name="{names.BASE_JOINTS[2]}" type="hinge" axis="0 0 1" damping="0"/>'
        f'<site name="{names.BASE_SITE}" pos="0 0 0" size="0.02" group="4"/>'
        f'<geom name="{names.BASE_GEOM}" class="body" type="box" size="{numbers(CHASSIS_HALF)}" pos="0 0 {CHASSIS_LIFT_OFF + bz}"/>'
        + wheels
        + f'<geom name="{names.COLUMN_GEOM}" class="body" type="box" size="0.09 0.14 {(COLUMN_TOP - 0.35) / 2:.4f}" pos="-0.12 0 {(COLUMN_TOP + 0.35) / 2:.4f}"/>'
        f'<body name="{names.TORSO_BODY}" pos="0 0 {COLUMN_TOP}" gravcomp="1">'  # self-locking lift screw
        f'<inertial pos="-0.05 0 0.1" mass="15" diaginertia="0.5 0.5 0.3"/>'
        f'<joint name="{names.LIFT_JOINT}" type="slide" axis="0 0 1" range="{numbers(LIFT_RANGE)}" damping="800" armature="5"/>'
        f'<geom name="{back}" class="body" type="box" size="0.08 0.13 0.06" pos="-0.08 0 0.0"/>'
        f'<geom name="{chest}" class="body" type="box" size="0.05 0.2 0.05" pos="{ARM_MOUNT_X - 0.08:.3f} 0 0"/>'
        f'<geom name="{neck}" class="body" type="capsule" fromto="-0.08 0 0.06 -0.08 0 0.3" size="0.03"/>'
        f'<geom name="{head}" class="body" type="box" size="0.04 0.09 0.04" pos="-0.06 0 0.34"/>'
        f'<geom name="{mount}" class="body" type="capsule" fromto="-0.06 0 0.38 -0.03 0 0.42" size="0.02"/>'
        f'<camera name="{names.HEAD_CAMERA}" pos="0.0 0 0.42" xyaxes="{head_axes}" fovy="65"/>'
        + _arm_xml("left")
        + _arm_xml("right")
        + "</body></body>"
    )


def robot_actuator_xml() -> str:
    """Base velocity servos (site transmission in the base frame), lift, arm and gripper servos."""
    site = names.BASE_SITE
    forward, lateral, turn = names.BASE_ACTUATORS
    xml = [
        f'<velocity name="{forward}" site="{site}" gear="1 0 0 0 0 0" kv="{BASE_KV_FORWARD}" '
        f'ctrlrange="-1 1" forcerange="{-BASE_FORCE} {BASE_FORCE}"/>',
        f'<velocity name="{lateral}" site="{site}" gear="0 1 0 0 0 0" kv="{BASE_KV_LATERAL}" '
        f'ctrlrange="0 0" forcerange="{-BASE_FORCE} {BASE_FORCE}"/>',
        f'<velocity name="{turn}" site="{site}" gear="0 0 0 0 0 1" kv="{BASE_KV_TURN}" '
        f'ctrlrange="-2 2" forcerange="{-BASE_TORQUE} {BASE_TORQUE}"/>',
        f'<position name="{names.LIFT_ACTUATOR}" joint="{names.LIFT_JOINT}" kp="60000" '
        f'ctrlrange="{numbers(LIFT_RANGE)}" forcerange="{-LIFT_FORCE} {LIFT_FORCE}"/>',
    ]
    for arm in ("left", "right"):
        for spec, name in zip(RM65_JOINTS, names.arm_actuators(arm)):
            xml.append(
                f'<position name="{name}" joint="{name}" kp="{spec.kp}" kv="{spec.kv}" ctrlrange="{-spec.limit} {spec.limit}" '
                f'forcerange="{-spec.effort} {spec.effort}"/>'
            )
        xml.append(
            f'<position name="{names.gripper_actuator(arm)}" joint="{names.finger_joints(arm)[0]}" kp="{FINGER_KP}" '
            f'ctrlrange="0 {FINGER_TRAVEL}" forcerange="{-FINGER_FORCE} {FINGER_FORCE}"/>'
        )
    return "".join(xml)


def robot_defaults_xml() -> str:
    """Default classes: ``body`` (chassis, torso), ``arm`` links, ``finger`` pads, ``visual`` only."""
    return (
        '<default class="body"><geom rgba="0.82 0.83 0.85 1" contype="1" conaffinity="1" friction="0.5"/></default>'
        '<default class="arm"><geom rgba="0.9 0.9 0.92 1" contype="1" conaffinity="1" friction="0.6" density="0"/></default>'
        '<default class="finger"><geom rgba="0.15 0.15 0.15 1" contype="1" conaffinity="1" condim="4" '
        'friction="1.5 0.02 0.001" solref="0.004 1" solimp="0.95 0.99 0.001" density="0"/></default>'
        '<default class="visual"><geom contype="0" conaffinity="0" group="2" density="0"/></default>'
    )


def robot_contact_xml() -> str:
    """Exclusions for link pairs of one arm that touch by construction at coincident joint origins."""
    pairs = []
    for arm in ("left", "right"):
        links = names.arm_bodies(arm)
        pairs += [(names.arm_base_body(arm), links[1]), (links[2], links[4])]
    return "".join(f'<exclude body1="{a}" body2="{b}"/>' for a, b in pairs)


def robot_equality_xml() -> str:
    """Each gripper's linkage: finger b mirrors finger a, so one servo centres the grip."""
    xml = []
    for arm in ("left", "right"):
        a, b = names.finger_joints(arm)
        xml.append(
            f'<joint name="{names.finger_coupling(arm)}" joint1="{b}" joint2="{a}" polycoef="0 1 0 0 0" '
            'solref="0.005 1"/>'
        )
    return "".join(xml)
