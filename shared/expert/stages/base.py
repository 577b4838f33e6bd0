"""What a stage is: an entry, a step each control period, and the outcome that ends it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from doorpass.expert.config import StageConfig
from doorpass.expert.stages.keypoints import DoorKeypoints
from doorpass.expert.stages.motion import RobotMotion
from doorpass.expert.stages.observation import Observation
from doorpass.sim.config import DoorConfig


class ExpertFailure(Exception):
    """The expert cannot go on; ``cause`` says why (reported, never raised out of ``act``)."""

    def __init__(self, cause: str) -> None:
        super().__init__(cause)
        self.cause = cause


@dataclass(frozen=True)
class Finished:
    """The stage did its job: the machine goes on to the next stage of its table."""


@dataclass(frozen=True)
class NeedsRecovery:
    """The stage lost the door or the lever: the machine goes to ``recover``."""

    cause: str


Outcome = Finished | NeedsRecovery
FINISHED = Finished()


@dataclass
class StageContext:
    """What every stage works with; one per expert, shared by its stages."""

    motion: RobotMotion
    keypoints: DoorKeypoints
    config: StageConfig
    door: DoorConfig
    """The simulated door's nominal mechanism (the latch's release angle)."""
    pull_start: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """(3,) base pose (x, y m, yaw rad) the pull began from, set by ``pull_open``: the swing of
    ``push_open`` continues the pull's turn from it."""


class DoorOpening:
    """When the door last opened further, for a stage that moves it open (a pull, a swing): one
    that has stopped opening for a while has stalled."""

    def __init__(self) -> None:
        self.best_angle = 0.0
        """Largest door angle since :meth:`start`, rad ..."""
        self.best_step = 0
        """... reached at this step of the stage."""

    def start(self, door_angle: float, step: int) -> None:
        """Watch from the door at ``door_angle`` (rad) at the stage's step ``step``."""
        self.best_angle, self.best_step = door_angle, step

    def update(self, door_angle: float, step: int, progress: float) -> None:
        """A door angle more than ``progress`` rad past the best so far is the new best."""
        if door_angle > self.best_angle + progress:
            self.best_angle, self.best_step = door_angle, step


class Stage:
    """One stage of the expert. The machine calls :meth:`enter` once when the stage begins, then
    :meth:`step` every control step until it returns an outcome (``None``: carry on); a stage that
    cannot go on raises :class:`ExpertFailure`. ``steps`` counts the control steps since the entry
    (the machine advances it after each step)."""

    name: ClassVar[str]

    def __init__(self, context: StageContext) -> None:
        self.context = context
        self.motion = context.motion
        self.keypoints = context.keypoints
        self.config = context.config
        self.door = context.door
        self.steps = 0

    def enter(self, obs: Observation) -> None:
        """Set the stage's first keyframes, paths and postures."""

    def step(self, obs: Observation) -> Outcome | None:
        raise NotImplementedError

    def seconds(self, since_step: int = 0) -> float:
        """Time since the stage's step ``since_step`` (0: since the entry), s."""
        return (self.steps - since_step) * self.motion.dt
