"""A right-hinged door seen in a mirror: the expert's one strategy, for both hinge sides.

The right-hinged world is the left-hinged one reflected in the plane y = 0 (``door_spec``), and the
robot is its own mirror image with the arms swapped: the right arm's chain reflected is the left
arm's, with joints 1, 4 and 6 turning the other way
(:data:`doorpass.sim.robot_spec.ARM_MIRROR_SIGNS`), and the world folds the arms in the mirror
image of their left-hinged start (:func:`doorpass.sim.world.home_arm_pose`). So the expert plans
for the left-hinged twin of the door in front of it (its own model of that twin, for the IK and
the keypoints) on the reflected observation, and its action, reflected back, is the one for the
real door. Reflecting a reading: y and yaw change sign, left and right swap (arms, hands, fingers),
joints 1, 4 and 6 of each arm change sign; angles of the door and the lever keep theirs (both doors
open at positive angles and press their levers negative).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from doorpass.expert.stages.observation import Observation
from doorpass.layout import ACTION_NAMES
from doorpass.sim.robot_spec import ARM_MIRROR_SIGNS
from doorpass.sim.scene_spec import compile_scene

REFLECT = np.diag([1.0, -1.0, 1.0])
"""The reflection in y = 0 of a world point."""

_SWAPS = (("left", "right"), ("finger_a", "finger_b"))
_OTHER_ARM = {"left": "right", "right": "left"}


def _other_side(name: str) -> str:
    """``name`` of the reflected part: left <-> right, and the two fingers of a gripper swapped
    (a reflected gripper has its fingers the other way round)."""
    for a, b in _SWAPS:
        name = name.replace(a, "\0").replace(b, a).replace("\0", b)
    return name


def _sign(name: str) -> float:
    """Sign an entry takes under the reflection: -1 for lateral positions, yaws and turn rates and
    for arm joints 1, 4 and 6, else 1."""
    if name.endswith(("_y", "_yaw", "_omega")):
        return -1.0
    if "_arm_j" in name:
        return ARM_MIRROR_SIGNS[int(name[-1]) - 1]
    return 1.0


def reflection(names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(source index, sign) per entry of a vector laid out by ``names``: its reflection is
    ``vector[source] * sign``. The reflection is its own inverse."""
    source = np.array([names.index(_other_side(n)) for n in names])
    return source, np.array([_sign(n) for n in names])


class DoorMirror:
    """The left-hinged twin of a right-hinged world and the reflections between them."""

    def __init__(self, world) -> None:
        self.geometry = dataclasses.replace(world.geometry, hinge_side="left")
        """The twin's door: the same shape, hinged on the left."""
        self.model: mujoco.MjModel = compile_scene(world.config, self.geometry)
        """The twin's model (the same joints in the same order as the world's)."""
        model = world.model
        if model.nq != model.njnt:
            raise ValueError("the mirror reflects models of one-degree-of-freedom joints only")
        in_qpos_order = sorted(range(model.njnt), key=lambda j: model.jnt_qposadr[j])
        self._qpos = reflection(tuple(model.joint(j).name for j in in_qpos_order))
        self._action = reflection(ACTION_NAMES)

    def observation(self, obs: Observation) -> Observation:
        """What the expert would read at the reflected state of the twin."""
        source, sign = self._qpos
        x, y, yaw = obs.base_pose
        return dataclasses.replace(
            obs,
            base_pose=np.array([x, -y, -yaw]),
            qpos=obs.qpos[source] * sign,
            tcp={arm: REFLECT @ obs.tcp[_OTHER_ARM[arm]] for arm in obs.tcp},
            grippers={arm: obs.grippers[_OTHER_ARM[arm]] for arm in obs.grippers},
        )

    def action(self, action: np.ndarray) -> np.ndarray:
        """The twin's action (17,) reflected for the real world."""
        source, sign = self._action
        return action[source] * sign
