"""The simulated world: robot, door and cameras stepped at the control rate over physics substeps.

``DoorWorld`` owns one ``MjModel`` / ``MjData`` and composes the parts that act on them, each in
its own module: the robot's actuation (:mod:`doorpass.sim.actuation`), the door's mechanism
(:mod:`doorpass.sim.door_mechanism`), contact accounting (:mod:`doorpass.sim.contacts`), the
stability check (:mod:`doorpass.sim.stability`), the scene's look (:mod:`doorpass.sim.appearance`),
the cameras (:mod:`doorpass.sim.rendering`) and what the robot's sensors make of it all
(:mod:`doorpass.sim.sensors`). The world itself resets episodes, runs the substeps in order and
reads the robot's state out.
"""

from __future__ import annotations

import math

# The rendering module chooses MuJoCo's GL backend, so it is imported before MuJoCo.
from doorpass.sim.rendering import Cameras  # isort: skip

import mujoco
import numpy as np

from doorpass.errors import ConfigError
from doorpass.layout import ARMS, PRIVILEGED_NAMES, STATE_NAMES, index
from doorpass.sim import names
from doorpass.sim.actuation import Actuation
from doorpass.sim.appearance import Appearance
from doorpass.sim.config import SimConfig
from doorpass.sim.contacts import ContactAccount
from doorpass.sim.door_mechanism import DoorMechanism
from doorpass.sim.door_geometry import DoorGeometry
from doorpass.sim.robot_spec import ARM_MIRROR_SIGNS, CHASSIS_HALF, FINGER_TRAVEL
from doorpass.sim.scene import Scene
from doorpass.sim.scene_spec import compile_scene
from doorpass.sim.sensors import Sensors
from doorpass.sim.stability import check_stable
from doorpass.sim.stats import StageProgress, WorldStats

HOME_ARM_POSE: dict[str, tuple[float, ...]] = {
    "left": (0.191, -0.372, -2.271, 0.943, 2.145, -1.035),
    "right": (-0.261, -2.194, 2.233, -1.667, 0.757, 0.405),
}
"""Folded arm pose at the start of an episode at a left-hinged door, rad (clear of the door and
the body)."""


def home_arm_pose(hinge_side: str) -> dict[str, np.ndarray]:
    """Arm -> (6,) folded joints at the start, rad: :data:`HOME_ARM_POSE`, or at a right-hinged
    door its mirror image (each arm folded as the other is at a left-hinged door)."""
    if hinge_side == "left":
        return {arm: np.array(HOME_ARM_POSE[arm]) for arm in ARMS}
    signs = np.array(ARM_MIRROR_SIGNS)
    return {"left": signs * HOME_ARM_POSE["right"], "right": signs * HOME_ARM_POSE["left"]}


class DoorWorld:
    """The world of one worker. Build once, then ``reset(scene)`` per episode.

    Rendering contexts are created on first use, so build the world inside the worker process. A
    scene whose door has another shape than the model's gets a model built for it (a compile, and
    new renderers on the next frame); ``model`` and ``data`` are then new objects.
    """

    def __init__(self, config: SimConfig):
        self.config = config
        self.substeps = _substeps(config)
        self.control_dt = self.substeps * config.control.physics_dt
        self.limit_steps = int(round(config.episode.time_limit / self.control_dt))
        """Control steps in an episode: ``episode.time_limit`` over the control period."""
        if self.limit_steps < 1:
            raise ConfigError(
                f"episode.time_limit={config.episode.time_limit:g} s: an episode needs at least one control "
                f"period of {self.control_dt:g} s"
            )
        self.sensors = Sensors(config.sensors, self.control_dt)
        self.scene: Scene | None = None
        self.progress = StageProgress()
        self.stats = WorldStats()
        self._start_pose = np.zeros(3)
        self._build(config.geometry)

    def _build(self, geometry: DoorGeometry) -> None:
        """The model of the door ``geometry`` and the parts that act on it."""
        config = self.config
        self.geometry = geometry
        """The door's shape the model is built for."""
        self.model = compile_scene(config, geometry)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._base_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in names.BASE_JOINTS])
        self._base_dof = np.array([m.jnt_dofadr[m.joint(n).id] for n in names.BASE_JOINTS])
        self._grip_site = m.site(names.HANDLE_GRIP_SITE).id
        self._tcp_sites = {arm: m.site(names.tcp_site(arm)).id for arm in ARMS}
        self.actuation = Actuation(m, config.actions)
        self.door = DoorMechanism(m, config.door)
        self.contacts = ContactAccount(m, config.episode.breaking_force)
        self.appearance = Appearance(m)
        self.cameras = Cameras(m, config.images)

    # ----------------------------------------------------------------- episode
    def reset(self, scene: Scene) -> None:
        """Put the world in ``scene``: door shape, physics, colours, lights, start pose; door shut, latched."""
        if scene.geometry != self.geometry:
            self.cameras.close()
            self._build(scene.geometry)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.scene = scene
        self.door.apply_physics(scene)
        self.appearance.apply(scene)
        d.qpos[self._base_qpos] = (scene.start_x, scene.start_y, scene.start_yaw)
        d.qpos[m.jnt_qposadr[m.joint(names.LIFT_JOINT).id]] = scene.start_lift
        for arm, pose in home_arm_pose(scene.geometry.hinge_side).items():
            for joint, q in zip(names.arm_joints(arm), pose):
                d.qpos[m.jnt_qposadr[m.joint(joint).id]] = q
        d.qpos[self.actuation.finger_qpos.ravel()] = FINGER_TRAVEL
        self.door.shut_and_latch(d)
        self.actuation.reset(d)
        self.sensors.reset(scene.seed, scene.sensors, self.actuation.hold_action())
        self._start_pose = np.array([scene.start_x, scene.start_y, scene.start_yaw])
        self.progress = StageProgress()
        self.stats = WorldStats()
        self.actuation.write_ctrl(d)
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
        With sensors on, the command executed is the one issued ``sensors.action_delay`` periods ago.
        """
        clamped = self.actuation.clamp(action)
        self.actuation.apply(self.sensors.command(clamped))
        return clamped

    @property
    def command_delay(self) -> int:
        """Control periods between :meth:`apply_action` and the command's execution (0: sensors off)."""
        return self.config.sensors.action_delay if self.config.sensors.enabled else 0

    def action_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high), each (17,) in ``ACTION_NAMES`` order."""
        return self.actuation.action_limits()

    def hold_action(self) -> np.ndarray:
        """The action that keeps the robot where it is: base still, joints at their present targets."""
        return self.actuation.hold_action()

    # -------------------------------------------------------------------- step
    def step(self) -> None:
        """Advance one control period; raises :class:`SimulationUnstable` if the physics diverged."""
        m, d = self.model, self.data
        push = self.scene.push if self.scene is not None else None
        self.contacts.begin_step()
        for _ in range(self.substeps):
            self.actuation.advance()
            self.actuation.write_ctrl(d)
            self.door.apply_forces(d, push, self.stats)
            mujoco.mj_step(m, d)
            self.door.update_latch(d, self.progress)
            self.contacts.watch(d, self.stats)
        check_stable(d)
        self._end_step()

    def _end_step(self) -> None:
        """Per control step: the episode's statistics and whether the base has passed."""
        d, stats = self.data, self.stats
        stats.max_door_angle = max(stats.max_door_angle, float(d.qpos[self.door.hinge_qpos]))
        yaw = d.qpos[self._base_qpos[2]]
        vx, vy = d.qvel[self._base_dof[:2]]
        lateral = abs(-math.sin(yaw) * vx + math.cos(yaw) * vy)
        stats.max_lateral_slip = max(stats.max_lateral_slip, lateral)
        stats.sum_lateral_slip += lateral
        stats.steps += 1
        self.contacts.end_step(stats)
        stats.joint_limit_events += int(self.actuation.at_joint_limit(d))
        if self.base_through_doorway():
            self.progress.passed = True
        if self.sensors.active:
            self.sensors.advance(self._pose_in_start_frame())

    def base_through_doorway(self) -> bool:
        """True when the base's whole footprint lies beyond the wall's far face (plus the margin)."""
        x, _, yaw = self.data.qpos[self._base_qpos]
        hx, hy, _ = CHASSIS_HALF
        reach = abs(math.cos(yaw)) * hx + abs(math.sin(yaw)) * hy
        return bool(x - reach > self.geometry.frame_depth + self.config.episode.pass_margin)

    # ---------------------------------------------------------------- readouts
    def state(self) -> np.ndarray:
        """Proprioception (20,) float32 in ``STATE_NAMES`` order, as the robot's sensors measure it
        (exact with sensors off); odometry in the start frame."""
        d = self.data
        _, _, yaw = d.qpos[self._base_qpos]
        vx, vy, omega = d.qvel[self._base_dof]
        out = np.empty(len(STATE_NAMES), dtype=np.float32)
        out[_STATE_ODOMETRY] = self._pose_in_start_frame()
        out[_STATE["base_v"]] = math.cos(yaw) * vx + math.sin(yaw) * vy
        out[_STATE["base_omega"]] = omega
        out[_STATE_JOINT_SLOTS] = d.qpos[self.actuation.servo_qpos]
        out[_STATE_GRIPPER_SLOTS] = 1.0 - d.qpos[self.actuation.finger_qpos].mean(axis=1) / FINGER_TRAVEL
        return self.sensors.read_state(out)

    def _pose_in_start_frame(self) -> np.ndarray:
        """The base's true pose (x m, y m, yaw rad) in the frame it started the episode in."""
        x, y, yaw = self.data.qpos[self._base_qpos]
        sx, sy, syaw = self._start_pose
        c, s = math.cos(syaw), math.sin(syaw)
        dx, dy = x - sx, y - sy
        return np.array([c * dx + s * dy, -s * dx + c * dy, _wrap(yaw - syaw)])

    def stamp(self) -> float:
        """The timestamp of an observation taken now, s: the simulation time, jittered with sensors on."""
        return self.sensors.stamp(self.time)

    def privileged(self) -> np.ndarray:
        """Simulator state (16,) float32 in ``PRIVILEGED_NAMES`` order."""
        d = self.data
        out = np.empty(len(PRIVILEGED_NAMES), dtype=np.float32)
        x, y, yaw = d.qpos[self._base_qpos]
        hx, hy, hz = d.site_xpos[self._grip_site]
        values = {
            "door_angle": d.qpos[self.door.hinge_qpos],
            "door_velocity": d.qvel[self.door.hinge_dof],
            "handle_angle": d.qpos[self.door.handle_qpos],
            "latched": float(d.eq_active[self.door.latch]),
            "base_x": x,
            "base_y": y,
            "base_yaw": _wrap(yaw),
            "handle_x": hx,
            "handle_y": hy,
            "handle_z": hz,
        }
        for arm in ARMS:  # where each hand is relative to the lever: what a wrist camera sees
            offset = d.site_xpos[self._grip_site] - d.site_xpos[self._tcp_sites[arm]]
            for axis, value in zip("xyz", offset):
                values[f"{arm}_hand_to_handle_{axis}"] = value
        for i, name in enumerate(PRIVILEGED_NAMES):
            out[i] = values[name]
        return out

    def door_angle(self) -> float:
        """Hinge angle, rad (0 = shut)."""
        return float(self.data.qpos[self.door.hinge_qpos])

    def handle_angle(self) -> float:
        """Lever angle, rad (negative = pressed)."""
        return float(self.data.qpos[self.door.handle_qpos])

    def latched(self) -> bool:
        return bool(self.data.eq_active[self.door.latch])

    def render(self, camera: str) -> np.ndarray:
        """(H, W, 3) uint8 image of an observation camera (``head``, ``left_wrist``, ``right_wrist``),
        as the camera sees it (exposure, blur and noise with sensors on)."""
        return self.sensors.read_image(camera, self.cameras.render(self.data, camera))

    def render_overview(self) -> np.ndarray:
        """(video_height, video_width, 3) uint8 third-person view for videos."""
        return self.cameras.render_overview(self.data)

    def close(self) -> None:
        self.cameras.close()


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


_STATE = {name: index(STATE_NAMES, name) for name in ("base_v", "base_omega")}
_STATE_ODOMETRY = np.array([index(STATE_NAMES, n) for n in ("odom_x", "odom_y", "odom_yaw")])
_STATE_JOINT_SLOTS = np.array(
    [index(STATE_NAMES, "lift")] + [index(STATE_NAMES, n) for a in ARMS for n in names.arm_joints(a)]
)
_STATE_GRIPPER_SLOTS = np.array([index(STATE_NAMES, f"{a}_gripper") for a in ARMS])
