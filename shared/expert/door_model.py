"""Where points on the door and the handle are for a given door and handle angle.

The stages place keypoints on the handle and the leaf (the paper's virtual keypoints) and need
them not only where the door is now but where it will be (the handle pressed down, the leaf swung
open). This evaluates the simulation model's own kinematics on a scratch copy of the state.
"""

from __future__ import annotations

import mujoco
import numpy as np

from doorpass.sim import names


class DoorModel:
    """Kinematics of the leaf and the lever of one model; see the module docstring."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self._data = mujoco.MjData(model)
        self._hinge = int(model.joint(names.DOOR_HINGE_JOINT).qposadr[0])
        self._handle = int(model.joint(names.HANDLE_JOINT).qposadr[0])
        self._leaf = model.body(names.DOOR_BODY).id
        self._lever = model.body(names.HANDLE_BODY).id
        grip = model.site(names.HANDLE_GRIP_SITE).id
        self._grip_rotation = np.zeros(9)
        mujoco.mju_quat2Mat(self._grip_rotation, model.site_quat[grip])
        self._grip_rotation = self._grip_rotation.reshape(3, 3)
        leaf_geom = model.geom(names.DOOR_LEAF_GEOM)
        self.leaf_thickness = float(2.0 * leaf_geom.size[0])
        """Leaf thickness, m."""
        self.leaf_edge_y = float(leaf_geom.pos[1] - leaf_geom.size[1])
        """y of the leaf's free edge in the leaf frame (negative), m."""

    def _set(self, door_angle: float, handle_angle: float) -> None:
        self._data.qpos[self._hinge] = door_angle
        self._data.qpos[self._handle] = handle_angle
        mujoco.mj_kinematics(self.model, self._data)

    def lever_keypoint(
        self, along: float, door_angle: float, handle_angle: float, standoff: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """World TCP pose that holds the lever ``along`` m from its pivot, for the given angles.

        The orientation is the handle grip frame's (x along the lever, y up through the lever's
        cross-section, z into the door); ``standoff`` moves the point back out along -z, m.
        Returns (position (3,), rotation (3, 3)).
        """
        self._set(door_angle, handle_angle)
        rot = self._data.xmat[self._lever].reshape(3, 3)
        frame = rot @ self._grip_rotation
        position = self._data.xpos[self._lever] + rot @ np.array([0.0, along, 0.0]) - standoff * frame[:, 2]
        return position, frame.copy()

    def leaf_point(self, local: np.ndarray, door_angle: float) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) of a point given in the leaf frame, and the leaf's rotation (3, 3).

        The leaf frame sits on the hinge axis at the floor with the world's axes when shut:
        x = -thickness .. 0 is front (robot) face .. back face, y runs from the hinge (0) to the
        free edge (negative), z up.
        """
        self._set(door_angle, 0.0)
        rot = self._data.xmat[self._leaf].reshape(3, 3)
        return self._data.xpos[self._leaf] + rot @ np.asarray(local, float), rot.copy()
