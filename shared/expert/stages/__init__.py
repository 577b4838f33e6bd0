"""The expert's stage machine (:mod:`doorpass.expert.stages.machine`: the stage overview and the
table of transitions), one module per stage (``handle`` holds the three on the lever), what the
stages command (:mod:`~doorpass.expert.stages.motion`), where on the door
(:mod:`~doorpass.expert.stages.keypoints`), and a right-hinged door seen as its left-hinged twin
(:mod:`~doorpass.expert.stages.mirror`)."""

from doorpass.expert.stages.machine import STAGES, DoorExpert

__all__ = ["STAGES", "DoorExpert"]
