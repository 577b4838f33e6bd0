"""The watchdog that commands a safe stop (:func:`doorpass.wire.hold_action`) when observations stop."""

from __future__ import annotations


class Watchdog:
    """Trips when the gateway has heard nothing for longer than ``timeout_ns``.

    States: ``waiting`` (no observation yet), ``ok``, ``tripped`` (until the next observation). The
    clock runs from the newest observation taken or chunk published, and stands still while a chunk
    is being computed (a robot that waits for its chunk sends nothing meanwhile).
    """

    def __init__(self, timeout_ns: int) -> None:
        self.timeout_ns = timeout_ns
        self.state = "waiting"
        self.trips = 0
        self._last_ns = 0

    def observed(self, now_ns: int) -> None:
        """An observation was taken: arms the watchdog (and clears a trip)."""
        self.state = "ok"
        self._last_ns = now_ns

    def published(self, now_ns: int) -> None:
        """A chunk went out."""
        self._last_ns = max(self._last_ns, now_ns)

    def check(self, now_ns: int, busy: bool) -> bool:
        """True once per trip: the moment silence passes the timeout."""
        if self.state != "ok" or busy or now_ns - self._last_ns <= self.timeout_ns:
            return False
        self.state = "tripped"
        self.trips += 1
        return True

    def to_json(self) -> dict[str, object]:
        return {"state": self.state, "timeout_ms": self.timeout_ns / 1e6, "trips": self.trips}
