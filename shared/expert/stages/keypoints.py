"""Where on the door the hands go: keypoints on the lever and the leaf, and how a hand holds each.

Every keypoint is a world TCP pose (position (3,) m, rotation (3, 3)) computed from the door model's
own kinematics for a given door and handle angle (rad), so a stage can aim where the door will be.
"""

from __future__ import annotations

import numpy as np

from doorpass.expert.config import StageConfig
from doorpass.expert.door_model import DoorModel
from doorpass.expert.stages.observation import Observation

FINGER_OUTER = 0.011
"""Distance from the TCP axis to a closed finger pad's outer face, m."""
LEVER_FREE_AXIS = np.array([1.0, 0.2, 1.0])
"""IK orientation weights about the TCP's x, y, z while on the lever: loose about the closing axis
y (pads clamp the lever from above and below whatever the hand's heading)."""
PUSH_FREE_AXIS = np.array([1.0, 1.0, 0.0])
"""... while pushing the leaf: free about the approach axis z."""
EDGE_PINCH_AXES = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
"""TCP axes (columns x, y, z) in the leaf frame pinching the free edge: approach along the leaf
toward the hinge, pads closing across the leaf's thickness."""
BRACE_AXES = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""TCP axes in the leaf frame bracing the back face: approach straight down, closing axis along
the leaf's normal."""


class DoorKeypoints:
    """Keypoints of the stage geometry (``StageConfig``) on one door model."""

    def __init__(self, door: DoorModel, config: StageConfig) -> None:
        self.door = door
        self.config = config

    def lever(self, arm: str, door_angle: float, handle_angle: float, standoff: float = 0.0):
        """``arm``'s grasp on the lever (the lever between its pads), ``standoff`` m in front of it."""
        s = self.config
        along = s.right_lever_along if arm == "right" else s.left_lever_along
        return self.door.lever_keypoint(along, door_angle, handle_angle, standoff - s.grasp_depth)

    def slipped(self, arm: str, obs: Observation) -> bool:
        """``arm``'s TCP is farther than ``slip_distance`` from its lever keypoint (at the measured
        door and handle angles): the grasp slipped."""
        keypoint, _ = self.lever(arm, obs.door_angle, obs.handle_angle)
        return float(np.linalg.norm(obs.tcp[arm] - keypoint)) > self.config.slip_distance

    def edge_pinch(self, door_angle: float, outside: float):
        """Right hand pinching the leaf's free edge below the handle; ``outside`` m off the edge.

        The TCP approaches along the leaf toward the hinge, its pads closing across the leaf.
        """
        s, door = self.config, self.door
        local = np.array([-0.5 * door.leaf_thickness, door.leaf_edge_y + s.pinch_depth - outside, s.pinch_height])
        position, leaf = door.leaf_point(local, door_angle)
        return position, leaf @ EDGE_PINCH_AXES

    def back_face_normal(self, door_angle: float) -> np.ndarray:
        """World unit vector (3,) out of the leaf's back face (toward a robot that has swung the
        door wide) at ``door_angle`` rad."""
        _, leaf = self.door.leaf_point(np.zeros(3), door_angle)
        return leaf[:, 0].copy()

    def brace(self, door_angle: float, behind: float, from_edge: float):
        """Left hand hanging down behind the leaf ``from_edge`` m in from its free edge, a closed
        finger's outer face on the back face; ``behind`` m between that face and the leaf (negative:
        pressed into it)."""
        s, door = self.config, self.door
        local = np.array([FINGER_OUTER + behind, door.leaf_edge_y + from_edge, s.brace_height])
        position, leaf = door.leaf_point(local, door_angle)
        return position, leaf @ BRACE_AXES
