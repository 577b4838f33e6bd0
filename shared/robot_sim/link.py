"""The robot's end of the wire: publish observations, receive chunks, ask for the gateway's status."""

from __future__ import annotations

import queue
import time
from typing import Any

from doorpass.errors import DoorpassError
from doorpass.wire import (
    ActionChunk,
    Observation,
    RobotKeys,
    SessionConfig,
    WireError,
    declare_control_publisher,
    decode_chunk,
    decode_status,
    encode_observation,
    open_session,
)


class RobotLinkError(DoorpassError):
    """No gateway answers for this robot, or it stopped answering."""


class RobotLink:
    """One robot's zenoh session: its liveliness token, the observation publisher, the chunk inbox.

    Args:
        robot_id: the robot (keys ``doorpass/<robot_id>/...``).
        session: how to reach the gateway.
    """

    def __init__(self, robot_id: str, session: SessionConfig) -> None:
        self.keys = RobotKeys(robot_id)
        self.session_config = session
        self.refused_chunks = 0
        """Chunk messages the decoder refused."""
        self._inbox: queue.Queue[tuple[ActionChunk, float]] = queue.Queue()
        self._session: Any = None
        self._declared: list[Any] = []

    def open(self, wait_s: float) -> None:
        """Open the session and wait up to ``wait_s`` s for the gateway's liveliness token."""
        self._session = open_session(self.session_config)
        session = self._session
        self._declared.append(session.liveliness().declare_token(self.keys.robot_alive))
        self._declared.append(session.declare_subscriber(self.keys.actions, self._on_chunk))
        self._publisher = declare_control_publisher(session, self.keys.observation)
        self._declared.append(self._publisher)
        deadline = time.monotonic() + wait_s
        while not self._gateway_alive():
            if time.monotonic() > deadline:
                self.close()
                raise RobotLinkError(
                    f"no gateway serves robot '{self.keys.robot_id}' ({self.session_config.describe()}) "
                    f"after {wait_s:g} s"
                )
            time.sleep(0.2)

    def close(self) -> None:
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared = []
        if self._session is not None:
            self._session.close()
            self._session = None

    def _gateway_alive(self) -> bool:
        replies = self._session.liveliness().get(self.keys.gateway_alive, timeout=1.0)
        return any(reply.ok is not None for reply in replies)

    def status(self, timeout_s: float = 5.0) -> dict[str, Any]:
        """The gateway's status (``docs/gateway.md``)."""
        for reply in self._session.get(self.keys.status, timeout=timeout_s):
            if reply.ok is not None:
                try:
                    return decode_status(reply.ok.payload.to_bytes())
                except WireError as error:
                    raise RobotLinkError(f"the gateway's status reply is refused: {error}") from None
        raise RobotLinkError(f"the gateway of robot '{self.keys.robot_id}' does not answer status queries")

    def publish(self, observation: Observation) -> None:
        self._publisher.put(encode_observation(observation))

    def next_chunk(self, timeout_s: float) -> tuple[ActionChunk, float] | None:
        """The oldest chunk received and its arrival (``time.perf_counter()``), or ``None`` after ``timeout_s``."""
        try:
            return self._inbox.get(timeout=timeout_s) if timeout_s > 0 else self._inbox.get_nowait()
        except queue.Empty:
            return None

    def _on_chunk(self, sample) -> None:
        arrival = time.perf_counter()
        try:
            chunk = decode_chunk(sample.payload.to_bytes())
        except WireError:
            self.refused_chunks += 1
            return
        if chunk.robot == self.keys.robot_id:
            self._inbox.put((chunk, arrival))
