"""One rollout in memory, as the expert produces it and the store keeps it.

T is the number of control steps; H, W the image size (180, 240 in every preset of the paper).
Vector layouts are those of :mod:`doorpass.layout`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from doorpass.layout import ACTION_NAMES, CAMERAS, PRIVILEGED_NAMES, STATE_NAMES


@dataclass
class EpisodeMeta:
    """What an episode is and how it went; JSON-ready."""

    seed: int
    """Scene seed: the episode's scene is drawn from it alone."""
    index: int
    """Index within its collection (with the collection seed, names the episode)."""
    collection_seed: int
    preset: str
    """Sim preset name (``configs/sim``)."""
    scenario: str
    """``nominal``, ``disturbance`` or ``unseen_colors``."""
    success: bool
    failure: str | None
    """``"<stage>: <cause>"`` for a failed episode, else ``None``."""
    stage_timeline: list[tuple[str, int]]
    """(stage name, first control step) in the order the expert entered them; revisits repeat."""
    scene: dict[str, Any]
    """Scene parameters drawn from the seed (start pose, door physics, colours, lights)."""
    stats: dict[str, Any] = field(default_factory=dict)
    """Per-episode measurements: joint-limit events, collisions, lateral slip, largest door angle."""

    def to_json(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["stage_timeline"] = [list(item) for item in self.stage_timeline]
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "EpisodeMeta":
        data = dict(data)
        data["stage_timeline"] = [(str(s), int(t)) for s, t in data["stage_timeline"]]
        return cls(**data)


@dataclass
class Episode:
    """Per-step arrays of one rollout plus its :class:`EpisodeMeta`."""

    images: dict[str, np.ndarray]
    """Camera name -> (T, H, W, 3) uint8."""
    state: np.ndarray
    """(T, len(STATE_NAMES)) float32, proprioception."""
    action: np.ndarray
    """(T, len(ACTION_NAMES)) float32, the command applied after observing step t."""
    privileged: np.ndarray
    """(T, len(PRIVILEGED_NAMES)) float32, simulator state for analysis."""
    timestamp: np.ndarray
    """(T,) float64, seconds since the episode started."""
    stage: np.ndarray
    """(T,) int16, index into ``stage_names`` of the expert's stage at each step."""
    stage_names: tuple[str, ...]
    meta: EpisodeMeta

    @property
    def steps(self) -> int:
        return int(self.state.shape[0])

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first array whose shape or dtype is off."""
        t = self.steps
        expected = {
            "state": (self.state, (t, len(STATE_NAMES)), np.float32),
            "action": (self.action, (t, len(ACTION_NAMES)), np.float32),
            "privileged": (self.privileged, (t, len(PRIVILEGED_NAMES)), np.float32),
            "timestamp": (self.timestamp, (t,), np.float64),
            "stage": (self.stage, (t,), np.int16),
        }
        if set(self.images) != set(CAMERAS):
            raise ValueError(f"images must have cameras {CAMERAS}, got {sorted(self.images)}")
        for name in CAMERAS:
            image = self.images[name]
            if image.dtype != np.uint8 or image.ndim != 4 or image.shape[0] != t or image.shape[3] != 3:
                raise ValueError(f"images/{name}: expected ({t}, H, W, 3) uint8, got {image.shape} {image.dtype}")
        for name, (array, shape, dtype) in expected.items():
            if array.shape != shape or array.dtype != dtype:
                raise ValueError(f"{name}: expected {shape} {np.dtype(dtype)}, got {array.shape} {array.dtype}")
