"""The robot, added to a model's ``MjSpec``: planar differential-drive base, lift, two RM65 arms with
two-finger grippers.

Built from primitives. The arm chain follows RealMan's RM65 URDF (joint origins as URDF xyz / rpy,
every joint about its local z); the model's ``eulerseq="XYZ"`` makes an Euler orientation read as
URDF rpy.
Frames: the base's x is forward, y left, z up; its origin is on the floor under the chassis centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from typing import Any

import mujoco

from doorpass.sim import names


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

ARM_MIRROR_SIGNS: tuple[float, ...] = (-1.0, 1.0, 1.0, -1.0, 1.0, -1.0)
"""The robot is its own mirror image in its x-z plane: the reflection of one arm at joint angles
q (rad) is the other arm at ``ARM_MIRROR_SIGNS * q`` (joints 1, 4 and 6 turn the other way; its
fingers swap; ``tests/test_expert_mirror.py`` checks every link)."""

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
GRIPPER_SERVO_FORCE = 160.0
"""Force limit of the gripper's servo, N. It drives finger a, and finger b's linkage pushes back on
it through a held object, so it carries both pads' squeeze: at most 80 N on each pad."""
FINGER_SPEED = 0.1
"""Finger speed limit, m/s (enforced on the servo target by the world): 0.4 s from open to shut."""
FINGER_KP = 12000.0
"""Gripper servo stiffness, N/m: the squeeze on each pad grows 6 N per mm the fingers are held
short of shut, up to the limit 13 mm before; the 22 mm lever holds them about 8 mm short, so the
pads squeeze it with about 50 N each."""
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


def _surface(kind: str) -> dict[str, Any]:
    """Geom settings of a part kind: ``body`` (chassis, torso), ``arm`` links, ``finger`` pads,
    ``visual`` only (no contacts, no mass)."""
    return {
        "body": {"rgba": (0.82, 0.83, 0.85, 1), "contype": 1, "conaffinity": 1, "friction": (0.5, 0.005, 0.0001)},
        "arm": {"rgba": (0.9, 0.9, 0.92, 1), "contype": 1, "conaffinity": 1, "friction": (0.6, 0.005, 0.0001), "density": 0},
        "finger": {
            "rgba": (0.15, 0.15, 0.15, 1), "contype": 1, "conaffinity": 1, "condim": 4, "friction": (1.5, 0.02, 0.001),
            "solref": (0.004, 1), "solimp": (0.95, 0.99, 0.001, 0.5, 2), "density": 0,
        },
        "visual": {"contype": 0, "conaffinity": 0, "group": 2, "density": 0},
    }[kind]  # fmt: skip


def _geom(body: mujoco.MjsBody, kind: str, shape: str, size: tuple[float, ...], **placement: Any) -> mujoco.MjsGeom:
    """A geom of ``kind`` (:func:`_surface`); ``shape`` is ``box``, ``capsule``, ``cylinder`` or ``sphere``."""
    geom_type = getattr(mujoco.mjtGeom, f"mjGEOM_{shape.upper()}")
    return body.add_geom(type=geom_type, size=(*size, 0, 0)[:3], **placement, **_surface(kind))


def _euler(element: Any, angles: tuple[float, float, float]) -> None:
    element.alt.type = mujoco.mjtOrientation.mjORIENTATION_EULER
    element.alt.euler = angles


def _xyaxes(element: Any, axes: tuple[float, ...]) -> None:
    element.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    element.alt.xyaxes = axes


def _inertial(body: mujoco.MjsBody, pos: tuple[float, ...], mass: float, diagonal: tuple[float, ...]) -> None:
    body.explicitinertial = True
    body.ipos, body.mass, body.inertia = pos, mass, diagonal


def _add_arm(chest: mujoco.MjsBody, arm: str) -> None:
    side = 1.0 if arm == "left" else -1.0
    mount = chest.add_body(name=names.arm_base_body(arm), pos=(ARM_MOUNT_X, side * ARM_MOUNT_Y, ARM_MOUNT_Z))
    _euler(mount, (0, HALF_PI, side * ARM_MOUNT_YAW))
    _geom(mount, "arm", "cylinder", (0.05, 0.03), name=names.arm_base_body(arm), pos=(0, 0, 0.03))
    _geom(mount, "arm", "capsule", (0.045,), name=names.arm_base_column_geom(arm), fromto=(0, 0, 0.06, 0, 0, 0.19))
    parent = mount
    chain = zip(RM65_JOINTS, names.arm_joints(arm), names.arm_bodies(arm), ARM_LINK_RADII)
    for i, (spec, joint, name, radius) in enumerate(chain):
        child = RM65_JOINTS[i + 1].xyz if i + 1 < len(RM65_JOINTS) else (0.0, 0.0, 0.0)
        link = parent.add_body(name=name, pos=spec.xyz, gravcomp=1)
        _euler(link, spec.rpy)
        _inertial(link, tuple(c / 2 for c in child), spec.mass, (spec.mass * 0.002,) * 3)
        link.add_joint(
            name=joint, type=mujoco.mjtJoint.mjJNT_HINGE, range=(-spec.limit, spec.limit), damping=JOINT_FRICTION_DAMPING,
            armature=spec.armature, actgravcomp=True,
        )  # fmt: skip
        if any(child):
            _geom(link, "arm", "capsule", (radius,), name=name, fromto=(0, 0, 0, *child))
        else:
            _geom(link, "arm", "sphere", (radius,), name=name)
        parent = link
    _add_gripper(parent, arm)


def _add_gripper(flange: mujoco.MjsBody, arm: str) -> None:
    """Palm on the flange (z = approach), two fingers sliding along the palm's y."""
    gripper = flange.add_body(name=names.gripper_body(arm), gravcomp=1)
    _inertial(gripper, (0, 0, 0.03), 0.5, (0.0006, 0.0006, 0.0004))
    _geom(gripper, "arm", "cylinder", (0.035, 0.012), name=names.flange_geom(arm), pos=(0, 0, 0.012))
    _geom(gripper, "arm", "box", (0.02, 0.055, 0.012), name=names.palm_geom(arm), pos=(0, 0, 0.035))
    gripper.add_site(name=names.tcp_site(arm), pos=(0, 0, TCP_OFFSET), size=(0.008, 0.005, 0.005), rgba=(1, 0, 0, 0.5), group=4)
    camera = gripper.add_camera(name=names.wrist_camera(arm), pos=(0.055, 0, 0.03), fovy=80)
    _xyaxes(camera, (0, -1, 0, -0.966, 0, -0.259))
    for joint, pad, side in zip(names.finger_joints(arm), names.pad_geoms(arm), (1.0, -1.0)):
        finger = gripper.add_body(name=joint, pos=(0, side * 0.006, 0), gravcomp=1)
        _inertial(finger, (0, 0, 0.075), 0.05, (1e-5, 1e-5, 1e-5))
        finger.add_joint(
            name=joint, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=(0, side, 0), range=(0, FINGER_TRAVEL), damping=10,
            armature=0.05,
        )  # fmt: skip
        _geom(finger, "finger", "box", (0.012, 0.005, 0.028), name=pad, pos=(0, 0, 0.075))


def add_robot(spec: mujoco.MjSpec) -> None:
    """The robot's bodies (base at the world origin; the world places it per episode), its contact
    exclusions, finger couplings and actuators."""
    _add_bodies(spec)
    for arm in ("left", "right"):  # link pairs of one arm that touch by construction at coincident joint origins
        links = names.arm_bodies(arm)
        for a, b in ((names.arm_base_body(arm), links[1]), (links[2], links[4])):
            spec.add_exclude(bodyname1=a, bodyname2=b)
    for arm in ("left", "right"):  # each gripper's linkage: finger b mirrors finger a, one servo centres the grip
        a, b = names.finger_joints(arm)
        coupling = spec.add_equality(
            name=names.finger_coupling(arm), type=mujoco.mjtEq.mjEQ_JOINT, name1=b, name2=a, solref=(0.005, 1)
        )
        coupling.data[:5] = (0, 1, 0, 0, 0)
    _add_actuators(spec)


def _add_bodies(spec: mujoco.MjSpec) -> None:
    bx, by, bz = CHASSIS_HALF
    base = spec.worldbody.add_body(name=names.BASE_BODY)
    _inertial(base, (0, 0, 0.2), BASE_MASS, (4, 4, 5))
    for joint, kind, axis in zip(names.BASE_JOINTS, ("SLIDE", "SLIDE", "HINGE"), ((1, 0, 0), (0, 1, 0), (0, 0, 1))):
        base.add_joint(name=joint, type=getattr(mujoco.mjtJoint, f"mjJNT_{kind}"), axis=axis, damping=0)
    base.add_site(name=names.BASE_SITE, pos=(0, 0, 0), size=(0.02, 0.005, 0.005), group=4)
    _geom(base, "body", "box", CHASSIS_HALF, name=names.BASE_GEOM, pos=(0, 0, CHASSIS_LIFT_OFF + bz))
    for y in (by + 0.005, -by - 0.005):
        wheel = _geom(base, "visual", "cylinder", (0.08, 0.03), pos=(0.0, y, 0.08), rgba=(0.1, 0.1, 0.1, 1))
        _euler(wheel, (HALF_PI, 0, 0))
    column_half = (0.09, 0.14, (COLUMN_TOP - 0.35) / 2)
    _geom(base, "body", "box", column_half, name=names.COLUMN_GEOM, pos=(-0.12, 0, (COLUMN_TOP + 0.35) / 2))
    torso = base.add_body(name=names.TORSO_BODY, pos=(0, 0, COLUMN_TOP), gravcomp=1)  # self-locking lift screw
    _inertial(torso, (-0.05, 0, 0.1), 15, (0.5, 0.5, 0.3))
    torso.add_joint(
        name=names.LIFT_JOINT, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=(0, 0, 1), range=LIFT_RANGE, damping=800, armature=5
    )
    back, chest, neck, head, mount = names.TORSO_GEOMS
    _geom(torso, "body", "box", (0.08, 0.13, 0.06), name=back, pos=(-0.08, 0, 0.0))
    _geom(torso, "body", "box", (0.05, 0.2, 0.05), name=chest, pos=(ARM_MOUNT_X - 0.08, 0, 0))
    _geom(torso, "body", "capsule", (0.03,), name=neck, fromto=(-0.08, 0, 0.06, -0.08, 0, 0.3))
    _geom(torso, "body", "box", (0.04, 0.09, 0.04), name=head, pos=(-0.06, 0, 0.34))
    _geom(torso, "body", "capsule", (0.02,), name=mount, fromto=(-0.06, 0, 0.38, -0.03, 0, 0.42))
    camera = torso.add_camera(name=names.HEAD_CAMERA, pos=(0.0, 0, 0.42), fovy=65)
    tilt = HEAD_CAMERA_TILT
    _xyaxes(camera, (0, -1, 0, math.sin(tilt), 0, math.cos(tilt)))
    _add_arm(torso, "left")
    _add_arm(torso, "right")


def _add_actuators(spec: mujoco.MjSpec) -> None:
    """Base velocity servos (site transmission in the base frame), lift, arm and gripper servos."""
    site = mujoco.mjtTrn.mjTRN_SITE
    joint = mujoco.mjtTrn.mjTRN_JOINT
    forward, lateral, turn = names.BASE_ACTUATORS
    for name, axis, kv, ctrl, force in (
        (forward, 0, BASE_KV_FORWARD, (-1, 1), BASE_FORCE),
        (lateral, 1, BASE_KV_LATERAL, (0, 0), BASE_FORCE),
        (turn, 5, BASE_KV_TURN, (-2, 2), BASE_TORQUE),
    ):
        gear = [0.0] * 6
        gear[axis] = 1.0
        servo = spec.add_actuator(
            name=name, trntype=site, target=names.BASE_SITE, gear=gear, ctrlrange=ctrl, forcerange=(-force, force)
        )
        servo.set_to_velocity(kv=kv)
    servos = [(names.LIFT_ACTUATOR, names.LIFT_JOINT, 60000.0, 0.0, LIFT_RANGE, LIFT_FORCE)]
    for arm in ("left", "right"):
        for joint_spec, name in zip(RM65_JOINTS, names.arm_actuators(arm)):
            limit = joint_spec.limit
            servos.append((name, name, joint_spec.kp, joint_spec.kv, (-limit, limit), joint_spec.effort))
        finger = names.finger_joints(arm)[0]
        servos.append((names.gripper_actuator(arm), finger, FINGER_KP, 0.0, (0, FINGER_TRAVEL), GRIPPER_SERVO_FORCE))
    for name, target, kp, kv, ctrl, force in servos:
        servo = spec.add_actuator(name=name, trntype=joint, target=target, ctrlrange=ctrl, forcerange=(-force, force))
        servo.set_to_position(kp=kp, kv=kv)
