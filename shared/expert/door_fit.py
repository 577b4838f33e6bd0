"""The expert's stage settings fitted to the door in front of it.

:class:`doorpass.expert.config.StageConfig` gives its places for the paper's door
(:data:`doorpass.sim.door_geometry.PAPER_DOOR`). For another door, each place moves with the
part of the door it serves, by the difference between that door and the paper's (so for the
paper's door every value stays exactly what the config says):

- the grasp pose's y by half the lever pivot's move along the wall (a wider leaf puts the lever
  farther from the centre; the right arm reaches the other half);
- the drive-through line's y so that the room beside the base is shared between the hinge side
  (where the opened leaf lies) and the latch side (where the right arm rides) as on the paper's
  door;
- the exit x with the wall's far face (a deeper frame is a longer doorway);
- the lift and the heights of the edge pinch and the brace with the lever's height (the arms then
  work in the postures they were tuned in);
- the left hand's place on the lever with the lever's tip (the right hand stays near the pivot).

The door's shape is what the simulator built (``DoorWorld.geometry``), as privileged as the door
state the expert already reads. The places are for a left-hinged door; a right-hinged one is
planned as its left-hinged twin (:mod:`doorpass.expert.stages.mirror`).
"""

from __future__ import annotations

import dataclasses

from doorpass.expert.config import ExpertConfig
from doorpass.sim.door_geometry import HANDLE_FROM_EDGE, PAPER_DOOR, ROBOT_WIDTH, DoorGeometry
from doorpass.sim.robot_spec import LIFT_RANGE


GRASP_FOLLOWS_LEVER = 0.5
"""Share of the lever pivot's move (along the wall) that the grasp pose follows; the right arm
reaches the rest. Following it wholly put the base of a narrow door so near the hinge side that
the leaf, swung wide, met the chassis."""


def lever_pivot_y(geometry: DoorGeometry) -> float:
    """World y of the lever's pivot on the shut leaf, m."""
    return geometry.side * (HANDLE_FROM_EDGE - geometry.leaf_width / 2)


def hinge_side_share(doorway_y: float) -> float:
    """The share of the paper's doorway room (its width less the robot's) that lies between the
    base and the hinge-side jamb when the base drives at ``doorway_y``."""
    half = PAPER_DOOR.opening_half_width
    return (half - ROBOT_WIDTH / 2 - doorway_y) / (2 * half - ROBOT_WIDTH)


def fit_to_door(config: ExpertConfig, geometry: DoorGeometry) -> ExpertConfig:
    """``config`` with its stage places moved for the door ``geometry`` (see the module docstring)."""
    s, paper = config.stages, PAPER_DOOR
    rise = geometry.handle_height - paper.handle_height
    widening = geometry.opening_half_width - paper.opening_half_width
    stages = dataclasses.replace(
        s,
        grasp_base_y=s.grasp_base_y + GRASP_FOLLOWS_LEVER * (lever_pivot_y(geometry) - lever_pivot_y(paper)),
        doorway_y=s.doorway_y + (1 - 2 * hinge_side_share(s.doorway_y)) * widening,
        exit_base_x=s.exit_base_x + (geometry.frame_depth - paper.frame_depth),
        lift=min(max(s.lift + rise, LIFT_RANGE[0]), LIFT_RANGE[1]),
        pinch_height=s.pinch_height + rise,
        brace_height=s.brace_height + rise,
        left_lever_along=s.left_lever_along + (geometry.lever_length - paper.lever_length),
    )
    return dataclasses.replace(config, stages=stages)

