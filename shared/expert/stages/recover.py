"""``recover``: let go, fold, wait for the door to swing shut, then start again from ``approach``."""

from __future__ import annotations

import numpy as np

from doorpass.expert.stages.base import FINISHED, Outcome, Stage, StageContext
from doorpass.expert.stages.motion import OPEN
from doorpass.expert.stages.observation import Observation
from doorpass.layout import ARMS


class Recover(Stage):
    """Both hands open and back off; after ``recover_release_time`` the left arm folds and the
    right goes straight back to its reaching posture (the next approach skips the unfolding), the
    base stops; done once the door has swung within ``recover_shut_angle`` of shut: the approach
    drives while the arms end their moves and the door latches, and reaches for the lever once it
    has."""

    name = "recover"

    def __init__(self, context: StageContext) -> None:
        super().__init__(context)
        self.doing = self._back_off

    def enter(self, obs: Observation) -> None:
        self.doing = self._back_off
        for arm in ARMS:
            self.motion.scheduler.set_gripper(arm, OPEN)

    def step(self, obs: Observation) -> Outcome | None:
        return self.doing(obs)

    def _back_off(self, obs: Observation) -> None:
        for arm in ARMS:
            self.motion.keyframe(arm, self.motion.backed_off(arm, obs, self.config.recover_backoff), obs)
        self.doing = self._fold

    def _fold(self, obs: Observation) -> None:
        motion = self.motion
        if self.seconds() > self.config.recover_release_time:
            motion.stow("left")
            motion.weights["right"] = np.ones(3)
            motion.joint_move("right", self.config.right_ready)
            motion.mpc.stop()
            self.doing = self._wait_for_door

    def _wait_for_door(self, obs: Observation) -> Outcome | None:
        if obs.latched or obs.door_angle < self.config.recover_shut_angle:
            return FINISHED
        return None
