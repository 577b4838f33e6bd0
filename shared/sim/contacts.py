"""Contact accounting: which geom pairs are measured, which are unintended, and what was touched.

One classification of the model's geoms (robot, hand, finger, obstacle, handle, which arm) gives
both pair tables:

- *watched*: the robot against the wall, frame, leaf or handle, finger pads on the handle (a
  grasp) excluded. Their normal forces are measured; one above ``episode.breaking_force`` is a
  breaking collision that ends the episode.
- *unintended*: contacts the expert should never make: robot links and body (not the hands)
  against the wall, frame, leaf or handle, and one arm against the other. Hands on the handle or
  the leaf are the task, the chassis on the floor is driving.

Both are checked after every physics substep; a control step counts once for each kind it had.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dataclasses import dataclass

import numpy as np

from doorpass.layout import ARMS
from doorpass.sim import names
from doorpass.sim.stats import WorldStats

if TYPE_CHECKING:
    import mujoco  # types only: these parts work on the model's and data's arrays


@dataclass(frozen=True)
class ContactTables:
    """(ngeom, ngeom) bool tables, symmetric: ``watched[a, b]`` and ``unintended[a, b]``."""

    watched: np.ndarray
    unintended: np.ndarray


def contact_tables(model: mujoco.MjModel) -> ContactTables:
    """Classify ``model``'s geoms once and build both pair tables."""
    body_of = [model.body(int(model.geom_bodyid[g])).name for g in range(model.ngeom)]
    robot_root = model.body(names.BASE_BODY).id
    robot = np.array([model.body_rootid[model.geom_bodyid[g]] == robot_root for g in range(model.ngeom)])
    obstacle = np.isin(body_of, [names.WALL_BODY, names.DOOR_BODY, names.HANDLE_BODY])
    hand = np.isin(body_of, [b for a in ARMS for b in (names.gripper_body(a), *names.finger_bodies(a))])
    finger = np.isin(body_of, [b for a in ARMS for b in names.finger_bodies(a)])
    handle = np.array([b == names.HANDLE_BODY for b in body_of])
    arm_of = np.array([next((a for a in ARMS if b.startswith(f"{a}_")), "") for b in body_of])

    hit = np.outer(robot, obstacle)
    grasp = np.outer(finger, handle)
    watched = (hit | hit.T) & ~(grasp | grasp.T)
    unintended = np.outer(robot & ~hand, obstacle)
    unintended |= (arm_of[:, None] != "") & (arm_of[None, :] != "") & (arm_of[:, None] != arm_of[None, :])
    return ContactTables(watched=watched, unintended=unintended | unintended.T)


class ContactAccount:
    """Watches the contacts of every substep and writes them into :class:`WorldStats`."""

    def __init__(self, model: mujoco.MjModel, breaking_force: float):
        self.model = model
        self.breaking_force = breaking_force
        self.tables = contact_tables(model)
        self._touching = False
        self._unintended = False

    def begin_step(self) -> None:
        self._touching = self._unintended = False

    def watch(self, data: mujoco.MjData, stats: WorldStats) -> None:
        """After a substep: note touches and unintended contacts; the largest watched force; the
        first breaking contact."""
        d = data
        if d.ncon == 0:
            return
        geoms = d.contact.geom
        if self.tables.unintended[geoms[:, 0], geoms[:, 1]].any():
            self._unintended = True
        hit = self.tables.watched[geoms[:, 0], geoms[:, 1]]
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
        stats.max_contact_force = max(stats.max_contact_force, force)
        if force > self.breaking_force and stats.breaking_contact is None:
            i = np.flatnonzero(hit)[np.flatnonzero(valid)[worst]]
            a, b = (self.model.geom(int(g)).name for g in geoms[i])
            stats.breaking_contact = f"{a}/{b}"

    def end_step(self, stats: WorldStats) -> None:
        stats.contact_steps += int(self._touching)
        stats.collision_events += int(self._unintended)
