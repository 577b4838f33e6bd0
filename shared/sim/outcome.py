"""How an episode of the world ended and how far it got: the fields every closed-loop runner reports.

The evaluator's rollouts (``doorpass eval``) and the simulated robot (``doorpass robot sim``) both
report these, read from the environment's last ``info``, so their episodes compare field by field.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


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
            "max_door_angle": float(info["max_door_angle"]),
            "passed": bool(info["passed"]),
            "seconds": float(info["time"]),
            "breaking_contact": info["stats"].get("breaking_contact"),
        }
