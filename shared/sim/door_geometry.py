"""The door's shape: leaf width, handle height, lever length, frame depth and the hinge side.

One :class:`DoorGeometry` is the sim config's nominal door (``geometry``; its defaults are the
paper's door, :data:`PAPER_DOOR`) and, drawn per scene when ``randomization.geometry`` is on, the
scene's. The model is built from it (:mod:`doorpass.sim.door_spec`); the expert reads it to place
its base and keypoints. Lengths in m. "Left" and "right" are as the robot sees the door from its
start side: a left-hinged door swings toward the robot about a hinge on its left, its lever near
the right edge.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from doorpass.errors import ConfigError

HingeSide = Literal["left", "right"]
HINGE_SIDES: tuple[HingeSide, ...] = ("left", "right")

LEAF_OVERLAP = 0.02
"""The leaf overlaps the doorway by this much on each side (it shuts against the frame), m."""
HINGE_GAP = 0.005
"""Hinge axis beyond the leaf's hinge edge, m."""
HANDLE_FROM_EDGE = 0.08
"""Lever pivot distance from the leaf's free edge, m."""
GRIP_FROM_TIP = 0.045
"""The lever's grip point (privileged ``handle_*``) this far in from its tip, m."""

ROBOT_WIDTH = 0.50
"""The base's width (its chassis), m."""
ROBOT_CLEARANCE = 0.10
"""The least room the robot needs beside its chassis on each side of the doorway, m."""
WIDEST_LEAF = 1.10
"""The widest leaf whose lever the robot reaches from its approach path, m."""
HANDLE_HEIGHTS = (0.85, 1.20)
"""Lever heights the arms reach at the lift's travel, m."""
LEVER_LENGTHS = (0.11, 0.18)
"""Lever lengths both hands fit on (the right hand near the pivot, the left near the tip), m."""
FRAME_DEPTHS = (0.08, 0.30)
"""Wall and frame depths the expert's drive path is laid out for, m."""


@dataclass(frozen=True)
class DoorGeometry:
    leaf_width: float = 0.94
    """Leaf width, m; the clear doorway is ``2 * LEAF_OVERLAP`` narrower."""
    handle_height: float = 1.0
    """Lever pivot height above the floor, m."""
    lever_length: float = 0.13
    """Lever length from its pivot, m."""
    frame_depth: float = 0.12
    """Depth of the wall and its frame, the length of the doorway the robot drives through, m."""
    hinge_side: HingeSide = "left"

    def __post_init__(self) -> None:
        check_geometry("geometry", *((value, value) for value in self.lengths()))
        if self.hinge_side not in HINGE_SIDES:
            raise ConfigError(f"config key 'geometry.hinge_side': {self.hinge_side!r} is not one of {HINGE_SIDES}")

    def lengths(self) -> tuple[float, float, float, float]:
        """(leaf_width, handle_height, lever_length, frame_depth), m."""
        return (self.leaf_width, self.handle_height, self.lever_length, self.frame_depth)

    @property
    def side(self) -> float:
        """+1 for a left-hinged door, -1 for a right-hinged one: the sign of the hinge's world y."""
        return 1.0 if self.hinge_side == "left" else -1.0

    @property
    def opening_half_width(self) -> float:
        """Half the clear doorway between the jambs, m."""
        return _nm(self.leaf_width / 2 - LEAF_OVERLAP)

    @property
    def hinge_offset(self) -> float:
        """The hinge axis's distance from the doorway's centre line, m (world y is ``side`` times it)."""
        return _nm(self.leaf_width / 2 + HINGE_GAP)

    @property
    def grip_from_pivot(self) -> float:
        """The grip point's distance along the lever from its pivot, m."""
        return _nm(self.lever_length - GRIP_FROM_TIP)


def check_geometry(key: str, leaf_width: tuple[float, float], handle_height: tuple[float, float],
                   lever_length: tuple[float, float], frame_depth: tuple[float, float]) -> None:
    """Raise :class:`ConfigError` naming ``key.<field>`` if any door between these (low, high)
    bounds is one the robot cannot pass or the expert cannot work: a doorway narrower than the
    robot and its clearance, a lever out of reach or too short for two hands, a wall too deep or
    too thin for the drive path."""
    need = ROBOT_WIDTH + 2 * ROBOT_CLEARANCE
    doorway = leaf_width[0] - 2 * LEAF_OVERLAP
    if doorway < need:
        raise ConfigError(
            f"config key '{key}.leaf_width': a {leaf_width[0]:g} m leaf leaves a {doorway:.2f} m doorway, narrower "
            f"than the {need:.2f} m the robot needs (its {ROBOT_WIDTH:.2f} m base and {ROBOT_CLEARANCE:.2f} m each side)"
        )
    if leaf_width[1] > WIDEST_LEAF:
        raise ConfigError(
            f"config key '{key}.leaf_width': a {leaf_width[1]:g} m leaf is wider than the {WIDEST_LEAF:g} m whose lever "
            "the robot reaches"
        )
    for name, (low, high), (least, most) in (
        ("handle_height", handle_height, HANDLE_HEIGHTS),
        ("lever_length", lever_length, LEVER_LENGTHS),
        ("frame_depth", frame_depth, FRAME_DEPTHS),
    ):
        if low < least or high > most:
            value = f"{low:g} m" if low == high else f"{low:g} .. {high:g} m"
            raise ConfigError(
                f"config key '{key}.{name}': {value} lies outside the {least:g} .. {most:g} m the robot is built for"
            )


def _nm(length: float) -> float:
    """A derived length rounded to the nanometre, so that the paper's door has its decimal figures."""
    return round(length, 9)


PAPER_DOOR = DoorGeometry()
"""The paper's door: 0.94 m leaf (0.90 m doorway), lever 1.0 m high and 0.13 m long, 0.12 m wall,
hinged on the left."""
