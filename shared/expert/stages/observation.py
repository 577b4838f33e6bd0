"""What the expert reads each control step: the simulator's privileged state, never a camera."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Observation:
    """One control step's reading of the world (privileged simulator state included)."""

    time: float
    """Simulated time, s."""
    base_pose: np.ndarray
    """(3,) world x, y (m), yaw (rad)."""
    base_speed: float
    """|forward speed|, m/s."""
    door_angle: float
    """Hinge angle, rad, 0 = shut."""
    handle_angle: float
    """Lever angle, rad, 0 = rest, negative = pressed."""
    latched: bool
    through_doorway: bool
    """The base's whole footprint is past the wall (``DoorWorld.base_through_doorway``)."""
    qpos: np.ndarray
    """(nq,) full simulator configuration (for the IK)."""
    tcp: dict[str, np.ndarray]
    """Arm -> (3,) measured world TCP position, m."""
    grippers: dict[str, float]
    """Arm -> measured finger closure, 0 = open, 1 = closed."""
