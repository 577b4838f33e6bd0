"""The task-space scheduler: end-effector targets that move gradually toward the stages' keyframes.

Rather than sending the IK solution of a keyframe straight to the joints, each control step the
scheduler moves every gripper's target pose a little toward its keyframe, with limited speed and
acceleration (a person's unhurried reach), and the IK follows the moving target. A keyframe may
move (a handle riding on an opening door): the target follows it under the same limits.

A track lives in one of two frames: ``world`` (a handle, the leaf) or ``base`` (a pose relative to the
robot's base, such as the folded arm, which must ride along when the base drives). Poses given to
and returned by the scheduler are world poses; ``base_pose`` is (x, y, yaw) of the base.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from doorpass.expert.config import SchedulerConfig
from doorpass.expert.geometry import rotation_exp, rotation_log, yaw_rotation
from doorpass.layout import ARMS


@dataclass
class PoseTrack:
    """One gripper's scheduled target and the keyframe it moves toward (world frame)."""

    position: np.ndarray
    """(3,) target position, m."""
    rotation: np.ndarray
    """(3, 3) target orientation."""
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """(3,) target velocity, m/s."""
    turn_rate: float = 0.0
    """Current rotation rate toward the keyframe, rad/s."""
    goal_position: np.ndarray | None = None
    goal_rotation: np.ndarray | None = None
    speed_scale: float = 1.0
    """Fraction of the speed limit this keyframe is approached with (slow, careful moves < 1)."""
    frame: str = "world"
    """``world`` or ``base``: the frame ``position``, ``rotation`` and the goal are kept in."""

    def distance(self) -> tuple[float, float]:
        """(m, rad) left to the keyframe."""
        if self.goal_position is None:
            return 0.0, 0.0
        return (
            float(np.linalg.norm(self.goal_position - self.position)),
            float(np.linalg.norm(rotation_log(self.rotation.T @ self.goal_rotation))),
        )


@dataclass
class ScalarTrack:
    """A rate-limited scalar target (lift height in m, gripper closure 0..1)."""

    value: float
    goal: float
    rate: float = 0.0


class TaskSpaceScheduler:
    """Moves gripper, lift and finger targets toward keyframes under speed and acceleration limits."""

    def __init__(self, config: SchedulerConfig, dt: float) -> None:
        self.config = config
        self.dt = dt
        self.arms: dict[str, PoseTrack] = {}
        self.lift: ScalarTrack | None = None
        self.grippers: dict[str, ScalarTrack] = {}

    def reset(
        self,
        poses: dict[str, tuple[np.ndarray, np.ndarray]],
        lift: float,
        grippers: dict[str, float],
    ) -> None:
        """Start from where the robot is: ``poses[arm] = (world position (3,), rotation (3, 3))``."""
        self.arms = {}
        for arm, (p, r) in poses.items():
            p, r = np.array(p, float), np.array(r, float)
            self.arms[arm] = PoseTrack(p, r, goal_position=p.copy(), goal_rotation=r.copy())
        self.lift = ScalarTrack(float(lift), float(lift))
        self.grippers = {arm: ScalarTrack(float(g), float(g)) for arm, g in grippers.items()}

    def set_keyframe(
        self,
        arm: str,
        position: np.ndarray,
        rotation: np.ndarray,
        base_pose: np.ndarray,
        frame: str = "world",
        speed_scale: float = 1.0,
    ) -> None:
        """Send ``arm``'s target toward the world pose ``position`` (3,) m, ``rotation`` (3, 3).

        ``frame="base"`` keeps the keyframe fixed relative to the base at ``base_pose`` (it rides
        along when the base moves); ``world`` keeps it fixed in the world.
        """
        if arm not in ARMS:
            raise KeyError(f"unknown arm '{arm}' (arms: {ARMS})")
        if frame not in ("world", "base"):
            raise ValueError(f"frame must be 'world' or 'base', got {frame!r}")
        track = self.arms[arm]
        if frame != track.frame:  # re-express the moving target in the new frame
            wp, wr = self.world_pose(arm, base_pose)
            wv = _to_world_vector(track.velocity, track.frame, base_pose)
            track.frame = frame
            track.position, track.rotation = _from_world(wp, wr, frame, base_pose)
            track.velocity = _from_world_vector(wv, frame, base_pose)
        track.goal_position, track.goal_rotation = _from_world(
            np.asarray(position, float), np.asarray(rotation, float), frame, base_pose
        )
        track.speed_scale = float(np.clip(speed_scale, 0.05, 1.0))

    def place(self, arm: str, position: np.ndarray, rotation: np.ndarray) -> None:
        """Put ``arm``'s target and keyframe at a world pose, at rest (where a joint-space move
        left the hand; the IK is already there, so nothing jumps)."""
        p, r = np.asarray(position, float).copy(), np.asarray(rotation, float).copy()
        self.arms[arm] = PoseTrack(p, r, goal_position=p.copy(), goal_rotation=r.copy())

    def world_pose(self, arm: str, base_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World (position (3,), rotation (3, 3)) of ``arm``'s current target."""
        track = self.arms[arm]
        return _to_world(track.position, track.rotation, track.frame, base_pose)

    def set_lift(self, height: float) -> None:
        self.lift.goal = float(height)

    def set_gripper(self, arm: str, closure: float) -> None:
        self.grippers[arm].goal = float(np.clip(closure, 0.0, 1.0))

    def arrived(self, arm: str) -> bool:
        """True when ``arm``'s target has reached its keyframe (and stopped): ``arrived_*``."""
        c = self.config
        track = self.arms[arm]
        d, a = track.distance()
        return d <= c.arrived_distance and a <= c.arrived_angle and float(np.linalg.norm(track.velocity)) < c.arrived_speed

    def grippers_arrived(self) -> bool:
        return all(abs(t.goal - t.value) < 1e-6 for t in self.grippers.values())

    def step(self) -> None:
        """Advance every target by one control period toward its keyframe (in its own frame)."""
        c, dt = self.config, self.dt
        for track in self.arms.values():
            self._step_pose(track)
        self._step_scalar(self.lift, c.max_lift_speed, c.max_lift_speed / c.ramp_time)
        for track in self.grippers.values():
            step = c.gripper_rate * dt
            track.value += float(np.clip(track.goal - track.value, -step, step))

    def _step_pose(self, track: PoseTrack) -> None:
        c, dt = self.config, self.dt
        v_max = c.max_speed * track.speed_scale
        offset = track.goal_position - track.position
        distance = float(np.linalg.norm(offset))
        # the fastest speed that can still stop on the keyframe in whole steps (stepping at it, then
        # slower by max_accel * dt each step, covers exactly ``distance``); the velocity then turns
        # toward it by at most max_accel * dt
        brake = 0.5 * c.max_accel * dt
        desired_speed = min(v_max, np.sqrt(2.0 * c.max_accel * distance + brake * brake) - brake)
        desired = offset / distance * desired_speed if distance > 1e-9 else np.zeros(3)
        change = desired - track.velocity
        limit = c.max_accel * dt
        norm = float(np.linalg.norm(change))
        if norm > limit:
            change *= limit / norm
        track.velocity = track.velocity + change
        move = track.velocity * dt
        if float(np.linalg.norm(move)) >= distance and distance <= limit * dt * 2.0:
            track.position = track.goal_position.copy()
            track.velocity = np.zeros(3)
        else:
            track.position = track.position + move

        rotvec = rotation_log(track.rotation.T @ track.goal_rotation)
        angle = float(np.linalg.norm(rotvec))
        w_max = c.max_turn_rate * track.speed_scale
        w_acc = c.max_turn_rate / c.ramp_time
        track.turn_rate = min(w_max, track.turn_rate + w_acc * dt, np.sqrt(2.0 * w_acc * angle))
        turn = min(track.turn_rate * dt, angle)
        if angle > 1e-9:
            track.rotation = track.rotation @ rotation_exp(rotvec / angle * turn)

    def _step_scalar(self, track: ScalarTrack, rate_max: float, accel: float) -> None:
        gap = track.goal - track.value
        track.rate = min(rate_max, track.rate + accel * self.dt, np.sqrt(2.0 * accel * abs(gap)))
        step = min(track.rate * self.dt, abs(gap))
        track.value += float(np.sign(gap)) * step
        if step == abs(gap):
            track.rate = 0.0


def _to_world(p: np.ndarray, r: np.ndarray, frame: str, base_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if frame == "world":
        return p.copy(), r.copy()
    rot = yaw_rotation(base_pose[2])
    return rot @ p + np.array([base_pose[0], base_pose[1], 0.0]), rot @ r


def _from_world(p: np.ndarray, r: np.ndarray, frame: str, base_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if frame == "world":
        return p.copy(), r.copy()
    rot = yaw_rotation(base_pose[2])
    return rot.T @ (p - np.array([base_pose[0], base_pose[1], 0.0])), rot.T @ r


def _to_world_vector(v: np.ndarray, frame: str, base_pose: np.ndarray) -> np.ndarray:
    return v.copy() if frame == "world" else yaw_rotation(base_pose[2]) @ v


def _from_world_vector(v: np.ndarray, frame: str, base_pose: np.ndarray) -> np.ndarray:
    return v.copy() if frame == "world" else yaw_rotation(base_pose[2]).T @ v
