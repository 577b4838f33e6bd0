"""Small geometry helpers shared by the expert's parts (angles, yaw rotations, rotation vectors)."""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Angle(s) in rad wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def yaw_rotation(yaw: float) -> np.ndarray:
    """(3, 3) rotation about world z by ``yaw`` rad."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_log(rotation: np.ndarray) -> np.ndarray:
    """(3,) axis * angle (rad) of a (3, 3) rotation matrix."""
    cos = np.clip((np.trace(rotation) - 1.0) * 0.5, -1.0, 1.0)
    angle = float(np.arccos(cos))
    skew = np.array(
        [rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0], rotation[1, 0] - rotation[0, 1]]
    )
    if angle < 1e-9:
        return 0.5 * skew
    if np.pi - angle < 1e-6:  # half turn: axis from the symmetric part
        axis = np.sqrt(np.maximum((np.diag(rotation) + 1.0) * 0.5, 0.0))
        axis *= np.where(skew >= 0, 1.0, -1.0) if np.any(skew) else 1.0
        return angle * axis / np.linalg.norm(axis)
    return angle * skew / (2.0 * np.sin(angle))


def rotation_exp(rotvec: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of the axis * angle vector ``rotvec`` (rad), Rodrigues' formula."""
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.eye(3)
    k = rotvec / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * (kx @ kx)
