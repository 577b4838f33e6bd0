"""Reference trajectories for the base, as the stages ask for them (drive along, back away, turn).

Every path is sampled every ``dt`` seconds with a trapezoidal speed profile (limited speed and
acceleration, starting and ending at rest), so the MPC gets a reference it can actually follow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from doorpass.expert.geometry import wrap_angle


@dataclass
class ReferencePath:
    """A base trajectory sampled every ``dt`` seconds: arrays of shape (M,), M >= 1.

    ``x``, ``y`` in m (world), ``yaw`` in rad (continuous, unwrapped), ``v`` in m/s (negative when
    reversing), ``omega`` in rad/s. The last sample is the goal; past it the reference stands still.
    """

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    dt: float

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @property
    def goal(self) -> np.ndarray:
        """(3,) final pose (x, y, yaw)."""
        return np.array([self.x[-1], self.y[-1], self.yaw[-1]])

    def window(self, start: int, count: int) -> np.ndarray:
        """(count, 5) samples ``(x, y, yaw, v, omega)`` from ``start``, at rest past the end."""
        steps = np.arange(start, start + count)
        idx = np.minimum(steps, len(self) - 1)
        out = np.stack([self.x[idx], self.y[idx], self.yaw[idx], self.v[idx], self.omega[idx]], axis=1)
        out[steps >= len(self) - 1, 3:] = 0.0
        return out


def _speed_profile(length: float, speed: float, accel: float, dt: float) -> np.ndarray:
    """Distance travelled (K,) at each sample of a rest-to-rest trapezoidal profile over ``length``."""
    s, v, out = 0.0, 0.0, [0.0]
    floor = 0.5 * accel * dt
    while s < length - 1e-6:
        v = max(min(speed, v + accel * dt, np.sqrt(2.0 * accel * max(length - s, 0.0))), floor)
        s = min(s + v * dt, length)
        out.append(s)
    return np.asarray(out)


def along_polyline(
    points: np.ndarray, speed: float, accel: float, dt: float, reverse: bool = False
) -> ReferencePath:
    """Drive through ``points`` (P, 2) in m; ``reverse`` drives backwards (yaw opposite the motion).

    Pass a dense polyline for a curve: heading follows the segment directions, interpolated.
    """
    points = np.asarray(points, dtype=float)
    seg = np.diff(points, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    keep = seg_len > 1e-9
    if not keep.any():
        raise ValueError("along_polyline needs at least two distinct points")
    points = np.vstack([points[:1], points[1:][keep]])
    seg, seg_len = seg[keep], seg_len[keep]
    arc = np.concatenate([[0.0], np.cumsum(seg_len)])
    heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
    # heading at the vertices: mean of adjacent segments, ends take their segment's heading
    vertex_heading = np.concatenate([[heading[0]], 0.5 * (heading[:-1] + heading[1:]), [heading[-1]]])
    s = _speed_profile(arc[-1], speed, accel, dt)
    x = np.interp(s, arc, points[:, 0])
    y = np.interp(s, arc, points[:, 1])
    yaw = np.interp(s, arc, vertex_heading) + (np.pi if reverse else 0.0)
    v = _rate(s, dt)
    return ReferencePath(x, y, yaw, -v if reverse else v, _rate(yaw, dt), dt)


def curve_onto_line(pose: np.ndarray, join: np.ndarray, lead: float, points: int) -> np.ndarray:
    """(points, 2) polyline of a cubic Bezier curve from ``pose`` (x, y m, yaw rad) to ``join``
    (x, y m), leaving along the pose's heading and arriving along world +x, its tangents ``lead``
    m long at both ends: the heading changes continuously, so a differential drive can follow it."""
    start = np.asarray(pose[:2], dtype=float)
    end = np.asarray(join, dtype=float)
    control = (start, start + lead * np.array([np.cos(pose[2]), np.sin(pose[2])]), end - (lead, 0.0), end)
    t = np.linspace(0.0, 1.0, points)[:, None]
    weights = ((1 - t) ** 3, 3 * (1 - t) ** 2 * t, 3 * (1 - t) * t**2, t**3)
    return sum(w * c for w, c in zip(weights, control))


def turn_in_place(pose: np.ndarray, yaw_to: float, omega: float, accel: float, dt: float) -> ReferencePath:
    """Turn at ``pose`` (x, y, yaw) to ``yaw_to`` (rad, taken the short way) at most ``omega`` rad/s."""
    delta = float(wrap_angle(yaw_to - pose[2]))
    s = _speed_profile(abs(delta), omega, accel, dt)
    yaw = pose[2] + np.sign(delta) * s
    n = len(s)
    return ReferencePath(np.full(n, pose[0]), np.full(n, pose[1]), yaw, np.zeros(n), _rate(yaw, dt), dt)


def concatenate(paths: list[ReferencePath]) -> ReferencePath:
    """Paths driven one after another; each should start where the previous one ends."""
    yaws = [paths[0].yaw]
    for path in paths[1:]:
        # shift by whole turns so the heading stays continuous
        turns = np.round((yaws[-1][-1] - path.yaw[0]) / (2.0 * np.pi))
        yaws.append(path.yaw + 2.0 * np.pi * turns)
    yaw = np.concatenate(yaws)
    dt = paths[0].dt
    return ReferencePath(
        np.concatenate([p.x for p in paths]),
        np.concatenate([p.y for p in paths]),
        yaw,
        np.concatenate([p.v for p in paths]),
        _rate(yaw, dt),
        dt,
    )


def _rate(values: np.ndarray, dt: float) -> np.ndarray:
    """Forward difference: the rate that takes sample k to k+1; 0 at the last sample."""
    return np.append(np.diff(values) / dt, 0.0)
