"""The watchdog that commands a safe stop (:func:`doorpass.wire.hold_action`) when observations stop
or a prediction overruns its deadline."""

from __future__ import annotations

SILENCE = "watchdog"
OVERDUE = "prediction_overdue"
"""The two reasons a trip gives (the safe stop's ``reason`` on the wire)."""


class Watchdog:
    """Trips when the gateway has heard nothing for longer than ``timeout_ns``, or when one
    prediction has run longer than ``prediction_timeout_ns``.

    States: ``waiting`` (no observation yet), ``ok``, ``tripped`` (until the next observation). The
    silence clock runs from the newest observation taken or chunk published, and stands still while
    a chunk is being computed (a robot that waits for its chunk sends nothing meanwhile); the
    prediction's own clock runs from the moment it started, so a model stuck inside a prediction
    still stops the robot.
    """

    def __init__(self, timeout_ns: int, prediction_timeout_ns: int) -> None:
        self.timeout_ns = timeout_ns
        self.prediction_timeout_ns = prediction_timeout_ns
        self.state = "waiting"
        self.trips = 0
        self.overdue_predictions = 0
        self.last_trip: str | None = None
        self._last_ns = 0
        self._overdue_since: int | None = None
        """Start of the prediction already reported overdue (one trip per prediction)."""

    def observed(self, now_ns: int) -> None:
        """An observation was taken: arms the watchdog (and clears a trip)."""
        self.state = "ok"
        self._last_ns = now_ns

    def published(self, now_ns: int) -> None:
        """A chunk went out."""
        self._last_ns = max(self._last_ns, now_ns)

    def check(self, now_ns: int, predicting_since_ns: int | None) -> str | None:
        """The reason (``SILENCE`` or ``OVERDUE``), once per trip, the moment one applies; else ``None``.

        ``predicting_since_ns``: when the prediction in progress started (``None``: none is).
        """
        if self.state == "waiting":
            return None
        if predicting_since_ns is not None:
            if now_ns - predicting_since_ns <= self.prediction_timeout_ns or self._overdue_since == predicting_since_ns:
                return None
            self._overdue_since = predicting_since_ns
            self.overdue_predictions += 1
            return self._trip(OVERDUE)
        if self.state != "ok" or now_ns - self._last_ns <= self.timeout_ns:
            return None
        return self._trip(SILENCE)

    def _trip(self, reason: str) -> str:
        self.state = "tripped"
        self.trips += 1
        self.last_trip = reason
        return reason

    def to_json(self) -> dict[str, object]:
        return {
            "state": self.state,
            "timeout_ms": self.timeout_ns / 1e6,
            "trips": self.trips,
            "last_trip": self.last_trip,
            "prediction_timeout_ms": self.prediction_timeout_ns / 1e6,
            "overdue_predictions": self.overdue_predictions,
        }
