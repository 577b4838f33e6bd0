"""The expert's stage machine (:mod:`doorpass.expert.stages.machine`: the stage overview and the
table of transitions), one module per stage (``handle`` holds the three on the lever), what the
stages command (:mod:`~doorpass.expert.stages.motion`) and where on the door
(:mod:`~doorpass.expert.stages.keypoints`)."""

from doorpass.expert.stages.machine import STAGES, DoorExpert

__all__ = ["STAGES", "DoorExpert"]
