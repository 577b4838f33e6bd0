"""The simulated world: robot, door and cameras stepped at the control rate over physics substeps.

``DoorWorld`` owns one ``MjModel`` / ``MjData``. Per control period it takes one action in
:data:`doorpass.layout.ACTION_NAMES` order, moves joint targets toward it at the joints' speed
limits, drives the base through the unicycle model (forward and turning velocity servos, lateral
velocity held at zero by the wheels' side grip), runs the door's latch, and watches for breaking
contacts and numerical blow-ups.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from doorpass.errors import ConfigError, DoorpassError
from doorpass.layout import ACTION_NAMES, ARMS, CAMERAS, PRIVILEGED_NAMES, STATE_NAMES, index
from doorpass.sim import names
from doorpass.sim.config import SimConfig
from doorpass.sim.door_mjcf import WALL_THICKNESS
from doorpass.sim.robot_mjcf import (
    CHASSIS_HALF,
    FINGER_SPEED,
    FINGER_TRAVEL,
    LIFT_RANGE,
    LIFT_SPEED,
    RM65_JOINTS,
)
from doorpass.sim.scene import Scene
from doorpass.sim.scene_mjcf import scene_xml

HOME_ARM_POSE: dict[str, tuple[float, ...]] = {
    "left": (0.191, -0.372, -2.271, 0.943, 2.145, -1.035),
    "right": (-0.261, -2.194, 2.233, -1.667, 0.757, 0.405),
}
"""Folded arm pose at the start of an episode, rad (clear of the door and the body)."""

JOINT_LIMIT_MARGIN = 0.01
"""An arm joint this close to its range limit (rad) counts as a joint-limit event."""

QACC_LIMIT = 1e7
"""Largest plausible generalized acceleration; beyond it the simulation is declared unstable."""


class SimulationUnstable(DoorpassError):
    """The physics diverged (NaN or huge accelerations, or MuJoCo reported bad accelerations)."""


@dataclass
class StageProgress:
    """How far the task got in this episode (lever and latch per substep, the rest per control step)."""

    handle_turned: bool = False
    unlatched: bool = False
    max_door_angle: float = 0.0
    passed: bool = False

    def to_json(self) -> dict[str, float | bool]:
        return {
            "handle_turned": self.handle_turned,
            "unlatched": self.unlatched,
            "max_door_angle": float(self.max_door_angle),
            "passed": self.passed,
        }


@dataclass
class WorldStats:
    """Per-episode measurements (they go into ``EpisodeMeta.stats``)."""

    max_lateral_slip: float = 0.0
    """Largest sideways speed of the base, m/s."""
    sum_lateral_slip: float = 0.0
    steps: int = 0
    max_contact_force: float = 0.0
    """Largest robot-vs-wall/frame/leaf normal contact force seen, N (grasp contacts excluded)."""
    breaking_contact: str | None = None
    """``"<robot geom>/<world geom>"`` of the first contact above the breaking force."""
    push_started: float | None = None
    """Time the disturbance push began, s."""
    contact_steps: int = 0
    """Control steps in which the robot touched the wall, frame or leaf (grasps excluded)."""
    joint_limit_steps: int = 0
    """Control steps that ended with an arm joint within 0.01 rad of its range limit."""

    def to_json(self) -> dict[str, float | int | str | None]:
        return {
            "max_lateral_slip": float(self.max_lateral_slip),
            "mean_lateral_slip": float(self.sum_lateral_slip / max(self.steps, 1)),
            "max_contact_force": float(self.max_contact_force),
            "breaking_contact": self.breaking_contact,
            "push_started": self.push_started,
            "contact_steps": self.contact_steps,
            "joint_limit_steps": self.joint_limit_steps,
        }


@dataclass
class _Command:
    base_v: float = 0.0
    base_omega: float = 0.0
    joints: np.ndarray = field(default_factory=lambda: np.zeros(len(_JOINT_SLOTS)))
    """Lift then left arm then right arm targets, as commanded."""
    grippers: np.ndarray = field(default_factory=lambda: np.zeros(len(ARMS)))


class DoorWorld:
    """The world of one worker. Build once, then ``reset(scene)`` per episode.

    Rendering contexts are created on first use, so build the world inside the worker process.
    """

    def __init__(self, config: SimConfig):
        self.config = config
        self.model = mujoco.MjModel.from_xml_string(scene_xml(config))
        self.data = mujoco.MjData(self.model)
        self.substeps = _substeps(config)
        self.control_dt = self.substeps * self.model.opt.timestep
        if round(config.episode.time_limit / self.control_dt) < 1:
            raise ConfigError(
                f"episode.time_limit={config.episode.time_limit:g} s: an episode needs at least one control "
                f"period of {self.control_dt:g} s"
            )
        m = self.model
        self._base_qpos = np.array([_qpos_address(m, n) for n in names.BASE_JOINTS])
        self._base_dof = np.array([_dof_address(m, n) for n in names.BASE_JOINTS])
        servo_joints = (names.LIFT_JOINT,) + names.arm_joints("left") + names.arm_joints("right")
        self._servo_qpos = np.array([_qpos_address(m, n) for n in servo_joints])
        self._servo_act = np.array([m.actuator(n).id for n in (names.LIFT_ACTUATOR,) + servo_joints[1:]])
        speeds = [LIFT_SPEED] + [s.speed for s in RM65_JOINTS] * 2
        self._servo_step = np.array(speeds) * m.opt.timestep
        self._servo_low = np.array([LIFT_RANGE[0]] + [-s.limit for s in RM65_JOINTS] * 2)
        self._servo_high = np.array([LIFT_RANGE[1]] + [s.limit for s in RM65_JOINTS] * 2)
        self._finger_qpos = np.array([[_qpos_address(m, n) for n in names.finger_joints(a)] for a in ARMS])
        self._gripper_act = np.array([m.actuator(names.gripper_actuator(a)).id for a in ARMS])
        self._base_act = np.array([m.actuator(n).id for n in names.BASE_ACTUATORS])
        self._hinge_qpos = _qpos_address(m, names.DOOR_HINGE_JOINT)
        self._hinge_dof = _dof_address(m, names.DOOR_HINGE_JOINT)
        self._hinge_jnt = m.joint(names.DOOR_HINGE_JOINT).id
        self._handle_qpos = _qpos_address(m, names.HANDLE_JOINT)
        self._latch = m.equality(names.LATCH_EQUALITY).id
        self._door_body = m.body(names.DOOR_BODY).id
        self._grip_site = m.site(names.HANDLE_GRIP_SITE).id
        self._edge_site = m.site(names.DOOR_EDGE_SITE).id
        self._hinge_site = m.site(names.DOOR_HINGE_SITE).id
        self._door_inertia = m.body_inertia[self._door_body].copy()
        self._door_mass = float(m.body_mass[self._door_body])
        self._hinge_damping = float(m.dof_damping[self._hinge_dof])
        """The scene's hinge damping; the closer's latch-speed damping is added near shut."""
        self._classify_geoms()
        self._geom_ids = {
            key: [m.geom(n).id for n in geoms]
            for key, geoms in {
                "door": [names.DOOR_LEAF_GEOM],
                "handle": [names.HANDLE_GEOM, "door_handle_hub", "door_rose", "door_spindle"],
                "frame": ["frame_left", "frame_right", "frame_head"],
                "wall": ["wall_left", "wall_right", "wall_top"],
                "floor": ["floor"],
            }.items()
        }
        self._light_ids = [m.light(n).id for n in names.LIGHTS]
        self._renderer: mujoco.Renderer | None = None
        self._video_renderer: mujoco.Renderer | None = None
        self.scene: Scene | None = None
        self.command = _Command()
        self._targets = np.zeros(len(servo_joints))
        """Servo targets now (lift, arms), moving toward the command at the speed limits."""
        self._openings = np.full(len(ARMS), FINGER_TRAVEL)
        """Gripper opening targets now, m."""
        self._finger_step = FINGER_SPEED * m.opt.timestep
        self.progress = StageProgress()
        self.stats = WorldStats()
        self._touching = False
        self._start_pose = np.zeros(3)

    # ----------------------------------------------------------------- episode
    def reset(self, scene: Scene) -> None:
        """Put the world in ``scene``: door physics, colours, lights, start pose; door shut, latched."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.scene = scene
        self._apply_scene(scene)
        d.qpos[self._base_qpos] = (scene.start_x, scene.start_y, scene.start_yaw)
        d.qpos[_qpos_address(m, names.LIFT_JOINT)] = scene.start_lift
        for arm in ARMS:
            for joint, q in zip(names.arm_joints(arm), HOME_ARM_POSE[arm]):
                d.qpos[_qpos_address(m, joint)] = q
        d.qpos[self._finger_qpos.ravel()] = FINGER_TRAVEL
        d.qpos[self._handle_qpos] = 0.0
        d.eq_active[self._latch] = 1
        self._targets = d.qpos[self._servo_qpos].copy()
        self._openings = np.full(len(ARMS), FINGER_TRAVEL)
        self.command = _Command(joints=self._targets.copy(), grippers=np.zeros(2))
        self._start_pose = np.array([scene.start_x, scene.start_y, scene.start_yaw])
        self.progress = StageProgress()
        self.stats = WorldStats()
        self._write_ctrl()
        mujoco.mj_forward(m, d)

    @property
    def time(self) -> float:
        return float(self.data.time)

    # ------------------------------------------------------------------ action
    def apply_action(self, action: np.ndarray) -> np.ndarray:
        """Set the command held for the next control period; returns the action as clamped.

        ``action`` is (17,) in ``ACTION_NAMES`` order: base (v m/s, omega rad/s), lift target (m),
        left arm targets (rad), left gripper (0 open .. 1 closed), right arm targets, right gripper.
        Values outside the documented limits are clamped; a wrong shape or NaN raises ``ValueError``.
        """
        try:
            action = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be {len(ACTION_NAMES)} numbers in ACTION_NAMES order") from None
        if action.shape != (len(ACTION_NAMES),):
            raise ValueError(f"action must have shape ({len(ACTION_NAMES)},) in ACTION_NAMES order, got {action.shape}")
        if not np.all(np.isfinite(action)):
            bad = [ACTION_NAMES[i] for i in np.flatnonzero(~np.isfinite(action))]
            raise ValueError(f"action has non-finite entries: {', '.join(bad)}")
        low, high = self.action_limits()
        clamped = np.clip(action, low, high)
        self.command.base_v = float(clamped[_BASE_V])
        self.command.base_omega = float(clamped[_BASE_OMEGA])
        self.command.joints = clamped[_JOINT_SLOTS]
        self.command.grippers = clamped[_GRIPPER_SLOTS]
        return clamped

    def action_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high), each (17,) in ``ACTION_NAMES`` order."""
        limits = self.config.actions
        low = np.zeros(len(ACTION_NAMES))
        high = np.ones(len(ACTION_NAMES))
        low[_BASE_V], high[_BASE_V] = limits.base_v
        low[_BASE_OMEGA], high[_BASE_OMEGA] = limits.base_omega
        low[_JOINT_SLOTS] = self._servo_low
        high[_JOINT_SLOTS] = self._servo_high
        return low, high

    def hold_action(self) -> np.ndarray:
        """The action that keeps the robot where it is: base still, joints at their present targets."""
        action = np.zeros(len(ACTION_NAMES))
        action[_JOINT_SLOTS] = self._targets
        action[_GRIPPER_SLOTS] = self.command.grippers
        return action

    # -------------------------------------------------------------------- step
    def step(self) -> None:
        """Advance one control period; raises :class:`SimulationUnstable` if the physics diverged."""
        m, d = self.model, self.data
        self._touching = False
        for _ in range(self.substeps):
            gap = self.command.joints - self._targets
            self._targets += np.minimum(np.maximum(gap, -self._servo_step), self._servo_step)
            gap = FINGER_TRAVEL * (1.0 - self.command.grippers) - self._openings
            self._openings += np.minimum(np.maximum(gap, -self._finger_step), self._finger_step)
            self._write_ctrl()
            self._door_forces()
            mujoco.mj_step(m, d)
            self._update_latch()
            self._watch_contacts()
        self._check_stable()
        self._update_progress()

    def _write_ctrl(self) -> None:
        d = self.data
        d.ctrl[self._servo_act] = self._targets
        d.ctrl[self._gripper_act] = self._openings
        d.ctrl[self._base_act] = (self.command.base_v, 0.0, self.command.base_omega)

    def _door_forces(self) -> None:
        """The closer's latch valve near shut, and the disturbance push.

        Below ``closing_zone`` a closing door meets the damping at which the closing spring's net
        torque (spring minus hinge friction) moves it at ``latch_speed``, raised in proportion while
        the door is faster (a valve's resistance grows with the flow), so it settles to the latch
        speed within a few centimetres whatever the scene's spring and mass. It goes into
        ``dof_damping``, which MuJoCo integrates implicitly: an explicit torque this large would
        reverse the motion within a substep and chatter.
        """
        m, d = self.model, self.data
        door = self.config.door
        angle = d.qpos[self._hinge_qpos]
        speed = -d.qvel[self._hinge_dof]
        damping = self._hinge_damping
        if angle < door.closing_zone and speed > 0.0:
            spring = m.jnt_stiffness[self._hinge_jnt] * (angle - m.qpos_spring[self._hinge_qpos])
            drive = spring - m.dof_frictionloss[self._hinge_dof]
            valve = drive / door.latch_speed * max(1.0, speed / door.latch_speed)
            damping = max(damping, valve)
        m.dof_damping[self._hinge_dof] = damping
        torque = 0.0
        push = self.scene.push if self.scene is not None else None
        if push is not None:
            started = self.stats.push_started
            if started is None and d.time >= push.time and angle >= push.min_door_angle:
                self.stats.push_started = started = float(d.time)
            if started is not None and d.time < started + push.duration:
                lever = np.linalg.norm(d.site_xpos[self._edge_site, :2] - d.site_xpos[self._hinge_site, :2])
                torque -= push.force * lever
        d.qfrc_applied[self._hinge_dof] = torque

    def _update_latch(self) -> None:
        d = self.data
        door = self.config.door
        handle = d.qpos[self._handle_qpos]
        if d.eq_active[self._latch]:
            if handle <= -door.unlatch_angle:
                d.eq_active[self._latch] = 0
                self.progress.unlatched = True
        elif d.qpos[self._hinge_qpos] < door.relatch_angle and handle > -door.unlatch_angle:
            d.eq_active[self._latch] = 1
        if handle <= -door.handle_turned_angle:
            self.progress.handle_turned = True

    def _classify_geoms(self) -> None:
        """``_watched_pair`` (ngeom, ngeom) bool: robot against wall, frame, leaf or handle, finger
        pads on the handle (a grasp) excluded; contacts of these pairs are measured."""
        m = self.model
        robot_root = m.body(names.BASE_BODY).id
        robot = np.array([m.body_rootid[m.geom_bodyid[g]] == robot_root for g in range(m.ngeom)])
        world_parts = {names.WALL_BODY, names.DOOR_BODY, names.HANDLE_BODY}
        obstacle = np.array(
            [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g]) in world_parts for g in range(m.ngeom)]
        )
        finger = np.zeros(m.ngeom, dtype=bool)
        for arm in ARMS:
            for body in names.finger_bodies(arm):
                finger |= m.geom_bodyid == m.body(body).id
        handle = m.geom_bodyid == m.body(names.HANDLE_BODY).id
        hit = np.outer(robot, obstacle)
        grasp = np.outer(finger, handle)
        self._watched_pair = (hit | hit.T) & ~(grasp | grasp.T)

    def _watch_contacts(self) -> None:
        d = self.data
        if d.ncon == 0:
            return
        geoms = d.contact.geom
        hit = self._watched_pair[geoms[:, 0], geoms[:, 1]]
        if not hit.any():
            return
        self._touching = True
        rows = d.contact.efc_address[hit]
        valid = rows >= 0
        if not valid.any():
            return
        forces = d.efc_force[rows[valid]]
        worst = int(np.argmax(forces))
        force = float(forces[worst])
        self.stats.max_contact_force = max(self.stats.max_contact_force, force)
        if force > self.config.episode.breaking_force and self.stats.breaking_contact is None:
            i = np.flatnonzero(hit)[np.flatnonzero(valid)[worst]]
            a, b = (mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in geoms[i])
            self.stats.breaking_contact = f"{a}/{b}"

    def _check_stable(self) -> None:
        d = self.data
        # MuJoCo resets the data silently after a bad state: its warning counters are the evidence.
        for warning in _INSTABILITY_WARNINGS:
            if d.warning[warning].number > 0:
                raise SimulationUnstable(f"simulation unstable at t={d.time:.3f} s (MuJoCo {warning.name})")
        finite = np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)) and np.all(np.isfinite(d.qacc))
        if not finite or np.max(np.abs(d.qacc)) > QACC_LIMIT:
            raise SimulationUnstable(f"simulation unstable at t={d.time:.3f} s (non-finite or huge accelerations)")

    def _update_progress(self) -> None:
        d = self.data
        self.progress.max_door_angle = max(self.progress.max_door_angle, float(d.qpos[self._hinge_qpos]))
        yaw = d.qpos[self._base_qpos[2]]
        vx, vy = d.qvel[self._base_dof[:2]]
        lateral = abs(-math.sin(yaw) * vx + math.cos(yaw) * vy)
        self.stats.max_lateral_slip = max(self.stats.max_lateral_slip, lateral)
        self.stats.sum_lateral_slip += lateral
        self.stats.steps += 1
        self.stats.contact_steps += int(self._touching)
        arms = d.qpos[self._servo_qpos[1:]]
        self.stats.joint_limit_steps += int(np.any(np.abs(arms) > self._servo_high[1:] - JOINT_LIMIT_MARGIN))
        if self.base_through_doorway():
            self.progress.passed = True

    def base_through_doorway(self) -> bool:
        """True when the base's whole footprint lies beyond the wall's far face (plus the margin)."""
        x, _, yaw = self.data.qpos[self._base_qpos]
        hx, hy, _ = CHASSIS_HALF
        reach = abs(math.cos(yaw)) * hx + abs(math.sin(yaw)) * hy
        return bool(x - reach > WALL_THICKNESS + self.config.episode.pass_margin)

    # ---------------------------------------------------------------- readouts
    def state(self) -> np.ndarray:
        """Proprioception (20,) float32 in ``STATE_NAMES`` order; odometry in the start frame."""
        d = self.data
        x, y, yaw = d.qpos[self._base_qpos]
        vx, vy, omega = d.qvel[self._base_dof]
        sx, sy, syaw = self._start_pose
        c, s = math.cos(syaw), math.sin(syaw)
        dx, dy = x - sx, y - sy
        out = np.empty(len(STATE_NAMES), dtype=np.float32)
        out[_STATE["odom_x"]] = c * dx + s * dy
        out[_STATE["odom_y"]] = -s * dx + c * dy
        out[_STATE["odom_yaw"]] = _wrap(yaw - syaw)
        out[_STATE["base_v"]] = math.cos(yaw) * vx + math.sin(yaw) * vy
        out[_STATE["base_omega"]] = omega
        out[_STATE_JOINT_SLOTS] = d.qpos[self._servo_qpos]
        out[_STATE_GRIPPER_SLOTS] = 1.0 - d.qpos[self._finger_qpos].mean(axis=1) / FINGER_TRAVEL
        return out

    def privileged(self) -> np.ndarray:
        """Simulator state (10,) float32 in ``PRIVILEGED_NAMES`` order."""
        d = self.data
        out = np.empty(len(PRIVILEGED_NAMES), dtype=np.float32)
        x, y, yaw = d.qpos[self._base_qpos]
        hx, hy, hz = d.site_xpos[self._grip_site]
        values = {
            "door_angle": d.qpos[self._hinge_qpos],
            "door_velocity": d.qvel[self._hinge_dof],
            "handle_angle": d.qpos[self._handle_qpos],
            "latched": float(d.eq_active[self._latch]),
            "base_x": x,
            "base_y": y,
            "base_yaw": _wrap(yaw),
            "handle_x": hx,
            "handle_y": hy,
            "handle_z": hz,
        }
        for i, name in enumerate(PRIVILEGED_NAMES):
            out[i] = values[name]
        return out

    def door_angle(self) -> float:
        return float(self.data.qpos[self._hinge_qpos])

    def handle_angle(self) -> float:
        return float(self.data.qpos[self._handle_qpos])

    def latched(self) -> bool:
        return bool(self.data.eq_active[self._latch])

    def render(self, camera: str) -> np.ndarray:
        """(H, W, 3) uint8 image of an observation camera (``head``, ``left_wrist``, ``right_wrist``)."""
        if camera not in CAMERAS:
            raise ValueError(f"camera must be one of {CAMERAS}, got {camera!r}")
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.config.images.height, self.config.images.width)
        self._renderer.update_scene(self.data, camera=camera)
        return self._renderer.render()

    def render_overview(self) -> np.ndarray:
        """(video_height, video_width, 3) uint8 third-person view for videos."""
        if self._video_renderer is None:
            images = self.config.images
            self._video_renderer = mujoco.Renderer(self.model, images.video_height, images.video_width)
        self._video_renderer.update_scene(self.data, camera=names.OVERVIEW_CAMERA)
        return self._video_renderer.render()

    def close(self) -> None:
        for renderer in (self._renderer, self._video_renderer):
            if renderer is not None:
                renderer.close()
        self._renderer = self._video_renderer = None

    # ---------------------------------------------------------------- scene
    def _apply_scene(self, scene: Scene) -> None:
        m = self.model
        m.body_mass[self._door_body] = scene.door_mass
        m.body_inertia[self._door_body] = self._door_inertia * (scene.door_mass / self._door_mass)
        self._hinge_damping = scene.hinge_damping
        m.dof_damping[self._hinge_dof] = scene.hinge_damping
        m.jnt_stiffness[self._hinge_jnt] = scene.hinge_stiffness
        m.dof_frictionloss[self._hinge_dof] = scene.hinge_frictionloss
        colors = {
            "door": scene.door_rgb,
            "handle": scene.handle_rgb,
            "frame": scene.frame_rgb,
            "wall": scene.wall_rgb,
            "floor": scene.floor_rgb,
        }
        for key, rgb in colors.items():
            m.geom_rgba[self._geom_ids[key], :3] = rgb
        for i, light_id in enumerate(self._light_ids):
            on = i < len(scene.lights)
            m.light_active[light_id] = on
            if on:
                light = scene.lights[i]
                m.light_dir[light_id] = light.direction
                m.light_diffuse[light_id] = light.diffuse
            else:
                m.light_diffuse[light_id] = 0.0
        m.vis.headlight.ambient[:] = scene.ambient


def _qpos_address(model: mujoco.MjModel, joint: str) -> int:
    return int(model.jnt_qposadr[model.joint(joint).id])


def _dof_address(model: mujoco.MjModel, joint: str) -> int:
    return int(model.jnt_dofadr[model.joint(joint).id])


def _substeps(config: SimConfig) -> int:
    ratio = 1.0 / (config.control.control_hz * config.control.physics_dt)
    steps = round(ratio)
    if steps < 1 or abs(ratio - steps) > 1e-6:
        raise ConfigError(
            f"control.control_hz={config.control.control_hz:g}: the control period is not a whole number "
            f"of physics steps of control.physics_dt={config.control.physics_dt:g} s"
        )
    return steps


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


_INSTABILITY_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
)

_JOINT_SLOTS = np.array(
    [index(ACTION_NAMES, "lift")]
    + [index(ACTION_NAMES, n) for a in ARMS for n in names.arm_joints(a)]
)
_GRIPPER_SLOTS = np.array([index(ACTION_NAMES, f"{a}_gripper") for a in ARMS])
_BASE_V = index(ACTION_NAMES, "base_v")
_BASE_OMEGA = index(ACTION_NAMES, "base_omega")
_STATE = {name: index(STATE_NAMES, name) for name in ("odom_x", "odom_y", "odom_yaw", "base_v", "base_omega")}
_STATE_JOINT_SLOTS = np.array(
    [index(STATE_NAMES, "lift")] + [index(STATE_NAMES, n) for a in ARMS for n in names.arm_joints(a)]
)
_STATE_GRIPPER_SLOTS = np.array([index(STATE_NAMES, f"{a}_gripper") for a in ARMS])
