"""How an episode of the world ends, and the fields every closed-loop runner reports about it.

:func:`episode_ending` is the one definition of an episode's endings (success, collision, timeout;
:meth:`Ending.unstable` for a diverged simulation): the Gymnasium environment and the expert's
recorded rollouts both ask it after every control step. :class:`EpisodeEnd` is what the evaluator's
rollouts (``doorpass eval``) and the simulated robot (``doorpass robot sim``) report, read from the
environment's last ``info``, so their episodes compare field by field.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from doorpass.sim.world import DoorWorld


@dataclass(frozen=True)
class Ending:
    """How an episode ended: ``failure`` is ``None`` for a success, else ``collision``, ``unstable``
    or ``timeout`` (``info["failure"]`` of the environment)."""

    failure: str | None
    cause: str
    """One phrase for people: ``passed through the doorway``, ``breaking collision <robot geom>/<world
    geom>``, ``time limit of 60 s`` or the instability's message."""

    @property
    def success(self) -> bool:
        return self.failure is None

    @property
    def truncated(self) -> bool:
        """Cut off by the time limit rather than ended by what happened (Gymnasium's distinction)."""
        return self.failure == "timeout"

    @staticmethod
    def unstable(error: Exception) -> "Ending":
        return Ending("unstable", str(error))


def episode_ending(world: DoorWorld, steps: int) -> Ending | None:
    """The ending after ``steps`` control steps of ``world``'s episode, or ``None`` while it goes on.

    A breaking collision ends it (even after passing); else the base through the doorway is a
    success; else reaching ``world.limit_steps`` (``episode.time_limit``) is a timeout.
    """
    contact = world.stats.breaking_contact
    if contact is not None:
        return Ending("collision", f"breaking collision {contact}")
    if world.progress.passed:
        return Ending(None, "passed through the doorway")
    if steps >= world.limit_steps:
        return Ending("timeout", f"time limit of {world.config.episode.time_limit:g} s")
    return None


@dataclass
class EpisodeEnd:
    """One episode's ending and progress (JSON-ready through ``dataclasses.asdict``)."""

    index: int
    """Episode index within the evaluation (its scene is ``scene_seed(seed, index)``)."""
    scene_seed: int
    success: bool
    failure: str | None
    """``collision``, ``unstable`` or ``timeout`` when it failed."""
    handle_turned: bool
    unlatched: bool
    max_door_angle: float
    """Largest hinge angle reached, rad."""
    passed: bool
    seconds: float
    """Simulated time until the episode ended, s (the time to pass for a success)."""
    breaking_contact: str | None
    """``"<robot geom>/<world geom>"`` of a contact beyond the breaking force, if any."""

    @staticmethod
    def fields_from_info(index: int, scene_seed: int, info: dict[str, Any]) -> dict[str, Any]:
        """This class's fields for episode ``index`` (scene ``scene_seed``) from the environment's
        last ``info`` (a subclass adds its own fields beside them)."""
        return {
            "index": index,
            "scene_seed": scene_seed,
            "success": bool(info["success"]),
            "failure": info["failure"],
            "handle_turned": bool(info["handle_turned"]),
            "unlatched": bool(info["unlatched"]),
            "max_door_angle": float(info["stats"]["max_door_angle"]),
            "passed": bool(info["passed"]),
            "seconds": float(info["time"]),
            "breaking_contact": info["stats"].get("breaking_contact"),
        }
