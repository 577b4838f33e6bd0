"""Episodes of the simulated robot: an observation every control step, the gateway's chunks executed.

Seeding is the evaluator's: episode ``index`` of evaluation seed ``seed`` is the scene
``scene_seed(seed, index)``, and the observation tells the gateway to seed the policy's sampling
noise with the same number when the episode starts, so stepped episodes repeat ``doorpass eval``'s.

* **stepped**: the robot asks for a chunk when it has no action left for this step and waits for
  the chunk that answers that observation; simulated time stands still meanwhile.
* **realtime**: the robot steps at the control rate on the wall clock. It asks for the next chunk
  while the current one still has as many steps left as the chunk latency it has seen (plus one),
  so the next chunk arrives before the current one runs out whenever the policy computes a chunk
  in less than the chunk's execution time. A chunk answering observation j gives the actions of
  steps j, j+1, ...; the robot executes those of the steps still ahead. With no action for a step
  it holds (:func:`doorpass.wire.hold_action`).

A model that averages a new chunk every step (ACT's temporal ensembling; the gateway's status says
so) is asked at every step in both modes, each answer replacing the plan.
"""

from __future__ import annotations

import math
import secrets
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from doorpass.errors import DoorpassError
from doorpass.robot_sim.link import RobotLink, RobotLinkError
from doorpass.seeding import scene_seed
from doorpass.sim.outcome import EpisodeEnd
from doorpass.wire import (
    ActionChunk, EpisodeMark, Observation, WireError, asks_every_step, decode_observation, encode_observation,
    hold_action,
)

REQUEST_RETRY_S = 1.0
"""Realtime: ask again when a request has gone unanswered this long."""


class SimRobotError(DoorpassError):
    """The simulated robot cannot run as asked (the served model reads what the world cannot give)."""


@dataclass
class RobotCounters:
    """What the robot counted during one episode."""

    chunks: int = 0
    """Chunks executed (realtime: received and used)."""
    safe_stops: int = 0
    held_steps: int = 0
    """Steps with no action of a chunk, when the robot held (realtime)."""
    late_steps: int = 0
    """Realtime steps that started behind the wall clock (the simulation was slower than real time)."""
    latency_s: list[float] = field(default_factory=list)
    """Observation published -> the chunk answering it received, s."""


@dataclass
class EpisodeResult(RobotCounters, EpisodeEnd):
    """One episode as the robot saw it (JSON-ready through :meth:`to_json`): the evaluator's
    episode fields (:class:`doorpass.sim.outcome.EpisodeEnd`), then the robot's counters."""

    def to_json(self) -> dict[str, Any]:
        result = asdict(self)
        del result["latency_s"]
        return result


class SimRobot:
    """The world ``env`` (a :class:`doorpass.sim.env.DoorPassEnv`) as robot ``link.keys.robot_id``.

    Args:
        link: an open :class:`RobotLink`.
        env: the environment, rendering the cameras the served model reads.
        wait_s: stepped mode: how long to wait for a chunk before giving up.
    """

    def __init__(self, link: RobotLink, env: Any, wait_s: float) -> None:
        self.link = link
        self.env = env
        self.wait_s = wait_s
        self.session = secrets.randbits(62) + 1
        """This run's robot session (a new one every start)."""
        self._seq = 0
        self.low, self.high = env.action_space.low, env.action_space.high
        self.period_s = 1.0 / env.config.control.control_hz
        self.every_step = False
        """The served model averages a new chunk every step: ask at every step (read from the
        gateway's status at each episode's start)."""

    def run_episode(self, evaluation_seed: int, index: int, realtime: bool) -> EpisodeResult:
        """Episode ``index`` of evaluation ``evaluation_seed``."""
        seed = scene_seed(evaluation_seed, index)
        observation, info = self.env.reset(seed=seed)
        self._drain()
        self.every_step = asks_every_step(self.link.status())
        counters = RobotCounters()
        run = self._realtime if realtime else self._stepped
        info = run(counters, EpisodeMark(index, seed, 0), observation, info)
        return EpisodeResult(**EpisodeEnd.fields_from_info(index, seed, info), **asdict(counters))

    # ------------------------------------------------------------------ stepped

    def _stepped(self, counters: RobotCounters, mark: EpisodeMark, observation, info) -> dict[str, Any]:
        plan: list[np.ndarray] = []
        step = 0
        while True:
            now = EpisodeMark(mark.id, mark.seed, step)
            if plan and not self.every_step:
                self._publish(now, False, observation, info)
            else:
                chunk, latency_s = self._request_chunk(now, observation, info)
                counters.latency_s.append(latency_s)
                counters.chunks += 1
                plan = list(chunk.actions)
            action = np.clip(plan.pop(0), self.low, self.high)
            observation, _, terminated, truncated, info = self.env.step(action)
            step += 1
            if terminated or truncated:
                return info

    def _request_chunk(self, mark: EpisodeMark, observation, info) -> tuple[ActionChunk, float]:
        """Publish this step's observation as a request; return the chunk answering it and the
        latency (published -> received, s). A request the gateway refused (unanswered after
        ``REQUEST_RETRY_S`` and newer than the last observation its status says it admitted, e.g.
        stale after a pause of this process) is sent again with a new sequence number and stamp:
        exact, as a refused observation never reached the model. A refusal that sending again
        cannot mend (the codec refuses the measurement itself) raises at once, with the reason."""
        deadline = time.monotonic() + self.wait_s
        while True:
            message, published = self._publish(mark, True, observation, info)
            seq = message.seq
            while (left := deadline - time.monotonic()) > 0:
                received = self._answer_to(seq, min(left, REQUEST_RETRY_S))
                if received is not None:
                    chunk, arrival = received
                    return chunk, arrival - published
                if self._refused(seq):
                    _raise_if_unsendable(message)
                    break
            else:
                raise RobotLinkError(f"no chunk answered observation {seq} within {self.wait_s:g} s")

    def _refused(self, seq: int) -> bool:
        """Whether the gateway's status shows observation ``seq`` of this session was not admitted."""
        status = self.link.status()
        return status.get("last_session") != self.session or status.get("last_seq", -1) < seq

    def _answer_to(self, seq: int, timeout_s: float) -> tuple[ActionChunk, float] | None:
        """The chunk answering observation ``seq`` and its arrival time, or ``None`` after
        ``timeout_s`` (safe stops and older answers are passed over)."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            received = self.link.next_chunk(left)
            if received is None:
                return None
            chunk, arrival = received
            answers = chunk.answers
            if not chunk.safe_stop and answers is not None and answers.session == self.session and answers.seq == seq:
                return chunk, arrival
        return None

    # ------------------------------------------------------------------ realtime

    def _realtime(self, counters: RobotCounters, mark: EpisodeMark, observation, info) -> dict[str, Any]:
        plan: dict[int, np.ndarray] = {}
        plan_seq = -1
        published: dict[int, float] = {}
        outstanding: tuple[int, float] | None = None
        last_action: np.ndarray | None = None
        chunk_rows = 1
        step = 0
        start = time.perf_counter()
        while True:
            while (received := self.link.next_chunk(0)) is not None:
                chunk, arrival = received
                answers = chunk.answers
                if chunk.safe_stop:
                    plan = {}  # the gateway lost us: hold until a new chunk comes
                    counters.safe_stops += 1
                    continue
                if answers is None or answers.session != self.session or answers.episode != mark.id:
                    continue
                if answers.seq in published:
                    counters.latency_s.append(arrival - published[answers.seq])
                if outstanding is not None and answers.seq >= outstanding[0]:
                    outstanding = None
                if answers.seq > plan_seq:
                    plan = {answers.step + i: row for i, row in enumerate(chunk.actions)}
                    plan_seq, chunk_rows = answers.seq, len(chunk.actions)
                    counters.chunks += 1
            left = sum(1 for s in plan if s >= step)
            lead = min(chunk_rows, self._latency_steps(counters.latency_s) + 1)
            expired = outstanding is not None and time.perf_counter() - outstanding[1] > REQUEST_RETRY_S
            request = (outstanding is None and (left <= lead or self.every_step)) or expired
            message, sent = self._publish(EpisodeMark(mark.id, mark.seed, step), request, observation, info)
            published[message.seq] = sent
            if request:
                outstanding = (message.seq, sent)
            if step in plan:
                last_action = plan[step]
                action = last_action
            else:
                action = hold_action(observation["state"], last_action)
                counters.held_steps += 1
            observation, _, terminated, truncated, info = self.env.step(np.clip(action, self.low, self.high))
            step += 1
            if terminated or truncated:
                return info
            delay = start + step * self.period_s - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            else:
                counters.late_steps += 1

    def _latency_steps(self, latency_s: list[float]) -> int:
        """Control steps the newest chunks took to arrive (the worst of the last five)."""
        if not latency_s:
            return 0
        return math.ceil(max(latency_s[-5:]) / self.period_s)

    # ------------------------------------------------------------------ both

    def _publish(self, mark: EpisodeMark, request: bool, observation, info) -> tuple[Observation, float]:
        """Publish one observation; returns it and ``time.perf_counter()`` at sending."""
        seq = self._seq
        self._seq += 1
        images = {camera: observation[camera] for camera in self.env.cameras}
        message = Observation(
            self.link.keys.robot_id, self.session, seq, time.time_ns(), mark, request,
            observation["state"], info["privileged"], images,
        )
        sent = time.perf_counter()
        self.link.publish(message)
        return message, sent

    def _drain(self) -> None:
        while self.link.next_chunk(0) is not None:
            pass


def _raise_if_unsendable(message: Observation) -> None:
    """:class:`RobotLinkError` naming the codec's reason when ``message`` itself is refused (a value
    out of range, say), which no resending mends; returns when the codec takes it."""
    try:
        decode_observation(encode_observation(message))
    except WireError as error:
        raise RobotLinkError(
            f"the gateway refuses observation {message.seq} ({error.reason}): {error}; sending it again cannot help"
        ) from None
