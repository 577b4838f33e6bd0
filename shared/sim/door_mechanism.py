"""The door's mechanism: latch, closing spring or closer, and the disturbance push.

MuJoCo holds the leaf, the hinge (with its spring, for the spring-hinge door) and the lever; this
module adds what a joint cannot: the latch (a joint equality switched through ``data.eq_active``),
the spring hinge's latch valve near shut or the scene's EN 1154 closer
(:mod:`doorpass.sim.closer`), and the ``disturbance`` scenario's push, and applies a scene's door
physics to the model.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from doorpass.sim import names
from doorpass.sim.closer import Closer
from doorpass.sim.config import DoorConfig
from doorpass.sim.scene import Push, Scene
from doorpass.sim.stats import StageProgress, WorldStats

if TYPE_CHECKING:
    import mujoco  # types only: these parts work on the model's and data's arrays


class DoorMechanism:
    """Latch, closer and push of the door in ``model``, configured by ``door``."""

    def __init__(self, model: mujoco.MjModel, door: DoorConfig):
        m = self.model = model
        self.door = door
        hinge = m.joint(names.DOOR_HINGE_JOINT)
        self.hinge_qpos = int(m.jnt_qposadr[hinge.id])
        self.hinge_dof = int(m.jnt_dofadr[hinge.id])
        self._hinge_jnt = hinge.id
        self.handle_qpos = int(m.jnt_qposadr[m.joint(names.HANDLE_JOINT).id])
        self.latch = m.equality(names.LATCH_EQUALITY).id
        self._door_body = m.body(names.DOOR_BODY).id
        self._edge_site = m.site(names.DOOR_EDGE_SITE).id
        self._hinge_site = m.site(names.DOOR_HINGE_SITE).id
        self._door_inertia = m.body_inertia[self._door_body].copy()
        self._door_mass = float(m.body_mass[self._door_body])
        self._hinge_damping = float(m.dof_damping[self.hinge_dof])
        """The scene's hinge damping; the closer's latch-speed damping is added near shut."""
        self._closer: Closer | None = None

    def apply_physics(self, scene: Scene) -> None:
        """The scene's leaf mass (inertia scaled with it), hinge damping, spring and friction."""
        m = self.model
        m.body_mass[self._door_body] = scene.door_mass
        m.body_inertia[self._door_body] = self._door_inertia * (scene.door_mass / self._door_mass)
        self._hinge_damping = scene.hinge_damping
        m.dof_damping[self.hinge_dof] = scene.hinge_damping
        m.jnt_stiffness[self._hinge_jnt] = scene.hinge_stiffness
        m.dof_frictionloss[self.hinge_dof] = scene.hinge_frictionloss
        self._closer = scene.closer

    def shut_and_latch(self, data: mujoco.MjData) -> None:
        """Lever at rest, latch engaged (the hinge is at 0 after ``mj_resetData``)."""
        data.qpos[self.handle_qpos] = 0.0
        data.eq_active[self.latch] = 1

    def apply_forces(self, data: mujoco.MjData, push: Push | None, stats: WorldStats) -> None:
        """Before a substep: the closer (or the spring hinge's latch valve), and the disturbance push.

        A closer's spring and friction go into ``qfrc_applied``, its valves' damping into
        ``dof_damping``. The spring hinge's latch valve acts below ``closing_zone``: a closing door
        meets the damping at which the spring's net torque (spring minus hinge friction) moves it
        at ``latch_speed``, raised in proportion while the door is faster (a valve's resistance
        grows with the flow), so it settles to the latch speed within a few centimetres whatever
        the scene's spring and mass. Damping goes into ``dof_damping``, which MuJoCo integrates
        implicitly: an explicit torque this large would reverse the motion within a substep and
        chatter. The push starts at ``push.time`` once the door is open ``push.min_door_angle``
        (``stats.push_started``) and lasts ``push.duration``.
        """
        m, d = self.model, data
        angle = float(d.qpos[self.hinge_qpos])
        velocity = float(d.qvel[self.hinge_dof])
        torque = 0.0
        if self._closer is not None:
            m.dof_damping[self.hinge_dof] = self._closer.damping(angle, velocity)
            torque += self._closer.torque(angle, velocity)
        else:
            m.dof_damping[self.hinge_dof] = self._spring_hinge_damping(angle, -velocity)
        if push is not None:
            started = stats.push_started
            if started is None and d.time >= push.time and angle >= push.min_door_angle:
                stats.push_started = started = float(d.time)
            if started is not None and d.time < started + push.duration:
                lever = np.linalg.norm(d.site_xpos[self._edge_site, :2] - d.site_xpos[self._hinge_site, :2])
                torque -= push.force * lever
        d.qfrc_applied[self.hinge_dof] = torque

    def _spring_hinge_damping(self, angle: float, closing_speed: float) -> float:
        """The spring hinge's damping with its latch valve (see :meth:`apply_forces`), N·m·s/rad."""
        m, door = self.model, self.door
        damping = self._hinge_damping
        if angle < door.closing_zone and closing_speed > 0.0:
            spring = m.jnt_stiffness[self._hinge_jnt] * (angle - m.qpos_spring[self.hinge_qpos])
            drive = spring - m.dof_frictionloss[self.hinge_dof]
            valve = drive / door.latch_speed * max(1.0, closing_speed / door.latch_speed)
            damping = max(damping, valve)
        return damping

    def update_latch(self, data: mujoco.MjData, progress: StageProgress) -> None:
        """After a substep: release the latch past the unlatch angle, engage it again once shut."""
        d = data
        door = self.door
        handle = d.qpos[self.handle_qpos]
        if d.eq_active[self.latch]:
            if handle <= -door.unlatch_angle:
                d.eq_active[self.latch] = 0
                progress.unlatched = True
        elif d.qpos[self.hinge_qpos] < door.relatch_angle and handle > -door.unlatch_angle:
            d.eq_active[self.latch] = 1
        if handle <= -door.handle_turned_angle:
            progress.handle_turned = True
