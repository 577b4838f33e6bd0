"""The store's layout, version and per-step shapes; the one home of its names.

``docs/store.md`` describes the same layout for readers without doorpass code. Bump
:data:`SCHEMA_VERSION` whenever a name, a shape, a dtype or the meaning of a field changes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from doorpass.errors import DoorpassError
from doorpass.layout import ACTION_NAMES, CAMERAS, PRIVILEGED_NAMES, STATE_NAMES

SCHEMA_VERSION = 2
"""Version of the on-disk layout, recorded at the store's root under ``ROOT_ATTR``; ``docs/store.md``
lists what each version changed (2: one definition of each episode statistic)."""

ROOT_ATTR = "doorpass_store"
"""Root attribute holding the schema version and the per-step shapes."""

EPISODES = "episodes"
"""Group of successful expert episodes: the training data."""
FAILED = "failed"
"""Group of failed expert episodes: kept for analysis, never trained on."""
STAGING = "staging"
"""Group of episodes being written; each is renamed into ``EPISODES`` or ``FAILED`` when whole."""
GROUPS: tuple[str, ...] = (EPISODES, FAILED, STAGING)

IMAGES = "images"
"""Sub-group of an episode holding one (T, H, W, 3) uint8 array per camera."""
VECTOR_ARRAYS: tuple[str, ...] = ("state", "action", "privileged", "timestamp", "stage")
"""Per-step arrays of an episode besides the images."""

_KEY = re.compile(r"^c(\d+)-e(\d+)$")


class StoreError(DoorpassError):
    """A store cannot be created, opened or written: path, permissions, disk."""


class StoreMismatchError(StoreError):
    """A store holds another schema version or other shapes than the ones asked for."""


def episode_key(collection_seed: int, index: int) -> str:
    """The name of episode ``index`` of collection ``collection_seed``, e.g. ``c0-e000007``.

    The key is the episode's identity: the same (seed, index) can be committed once only.
    """
    if collection_seed < 0 or index < 0:
        raise ValueError(f"seeds and indices are non-negative, got {collection_seed}, {index}")
    return f"c{collection_seed}-e{index:06d}"


def parse_key(key: str) -> tuple[int, int]:
    """(collection seed, index) of an episode key; ``ValueError`` if ``key`` is not one."""
    match = _KEY.match(key)
    if not match:
        raise ValueError(f"'{key}' is not an episode key (c<seed>-e<index>)")
    return int(match.group(1)), int(match.group(2))


def sort_keys(keys: list[str]) -> list[str]:
    """Episode keys in (collection seed, index) order."""
    return sorted(keys, key=parse_key)


@dataclass(frozen=True)
class StoreShapes:
    """What one step of every episode in a store looks like.

    ``image`` is (H, W, 3) of every camera; the vector layouts are those of :mod:`doorpass.layout`
    at the time the store was created, so a layout change is caught as a mismatch.
    """

    image: tuple[int, int, int]
    cameras: tuple[str, ...] = CAMERAS
    state_names: tuple[str, ...] = STATE_NAMES
    action_names: tuple[str, ...] = ACTION_NAMES
    privileged_names: tuple[str, ...] = PRIVILEGED_NAMES

    @classmethod
    def for_images(cls, height: int, width: int) -> "StoreShapes":
        """The shapes of a store of ``height`` x ``width`` RGB images and today's vector layouts."""
        return cls(image=(int(height), int(width), 3))

    def per_step(self) -> dict[str, tuple[int, ...]]:
        """Array name -> shape of one step, e.g. ``{"images/head": (180, 240, 3), "state": (20,)}``."""
        shapes: dict[str, tuple[int, ...]] = {f"{IMAGES}/{camera}": self.image for camera in self.cameras}
        shapes.update(
            state=(len(self.state_names),),
            action=(len(self.action_names),),
            privileged=(len(self.privileged_names),),
            timestamp=(),
            stage=(),
        )
        return shapes

    def difference(self, other: "StoreShapes") -> str | None:
        """A phrase naming the first way ``other`` differs from these shapes, or ``None``."""
        if self.image != other.image:
            return f"{_size(self.image)} images, not {_size(other.image)}"
        for name in ("cameras", "state_names", "action_names", "privileged_names"):
            mine, theirs = getattr(self, name), getattr(other, name)
            if mine != theirs:
                return f"{name.replace('_', ' ')} {list(mine)}, not {list(theirs)}"
        return None

    def to_json(self) -> dict[str, Any]:
        return {
            "image": list(self.image),
            "cameras": list(self.cameras),
            "state_names": list(self.state_names),
            "action_names": list(self.action_names),
            "privileged_names": list(self.privileged_names),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "StoreShapes":
        return cls(
            image=tuple(int(v) for v in data["image"]),  # type: ignore[arg-type]
            cameras=tuple(data["cameras"]),
            state_names=tuple(data["state_names"]),
            action_names=tuple(data["action_names"]),
            privileged_names=tuple(data["privileged_names"]),
        )


def _size(image: tuple[int, ...]) -> str:
    return f"{image[0]}x{image[1]}"
