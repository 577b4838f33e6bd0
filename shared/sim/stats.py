"""What one episode of the world measured: stage progress and per-episode statistics.

Plain dataclasses, no MuJoCo: the world's parts write into them as the episode runs, and their
``to_json()`` is what ``info`` of the environment and ``EpisodeMeta.stats`` of a recorded episode
hold (``docs/simulation.md`` and ``docs/store.md`` list the keys).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class StageProgress:
    """How far the task got in this episode (lever and latch per substep, ``passed`` per control step)."""

    handle_turned: bool = False
    unlatched: bool = False
    passed: bool = False

    def to_json(self) -> dict[str, bool]:
        return {"handle_turned": self.handle_turned, "unlatched": self.unlatched, "passed": self.passed}


@dataclass
class WorldStats:
    """Per-episode measurements (they go into ``EpisodeMeta.stats``)."""

    max_lateral_slip: float = 0.0
    """Largest sideways speed of the base, m/s."""
    sum_lateral_slip: float = 0.0
    """Sum of the sideways speed over the control steps, m/s (the mean is reported)."""
    steps: int = 0
    """Control steps simulated."""
    max_door_angle: float = 0.0
    """Largest hinge angle at the end of a control step, rad."""
    max_contact_force: float = 0.0
    """Largest robot-vs-wall/frame/leaf normal contact force seen, N (grasp contacts excluded)."""
    breaking_contact: str | None = None
    """``"<robot geom>/<world geom>"`` of the first contact above the breaking force."""
    push_started: float | None = None
    """Time the disturbance push began, s."""
    contact_steps: int = 0
    """Control steps in which the robot touched the wall, frame or leaf (grasps excluded)."""
    collision_events: int = 0
    """Control steps with an unintended contact (:mod:`doorpass.sim.contacts`) in any substep."""
    joint_limit_events: int = 0
    """Control steps that ended with an arm joint within ``JOINT_LIMIT_MARGIN`` of its range end."""

    def to_json(self) -> dict[str, float | int | str | None]:
        return {
            "max_lateral_slip": float(self.max_lateral_slip),
            "mean_lateral_slip": float(self.sum_lateral_slip / max(self.steps, 1)),
            "max_door_angle": float(self.max_door_angle),
            "max_contact_force": float(self.max_contact_force),
            "breaking_contact": self.breaking_contact,
            "push_started": self.push_started,
            "contact_steps": self.contact_steps,
            "collision_events": self.collision_events,
            "joint_limit_events": self.joint_limit_events,
        }
