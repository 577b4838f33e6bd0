"""The gateway's counters, as its status queryable reports them."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from doorpass.wire import REASONS

LATENCY_WINDOW = 1000
"""Chunks the latency percentiles are taken over (the newest)."""


@dataclass
class GatewayStats:
    """Counts since the gateway started, and the latency of the newest chunks."""

    observations: int = 0
    """Observations taken."""
    last_seq: int | None = None
    """Sequence number of the newest observation taken."""
    last_session: int | None = None
    """Robot session of the newest observation taken."""
    chunks_sent: int = 0
    safe_stops_sent: int = 0
    late_chunks_dropped: int = 0
    """Chunks whose prediction finished after its deadline had sent a safe stop: never published."""
    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REASONS, 0))
    """Refused messages by reason (every reason listed, zeros included)."""
    latency_s: deque[float] = field(default_factory=lambda: deque(maxlen=LATENCY_WINDOW))
    """Arrival of the observation a chunk answers to the chunk's publication, s."""

    def latency_ms(self) -> dict[str, float | int | None]:
        """``p50``, ``p99`` (ms, ``None`` before the first chunk) and ``count`` of the window."""
        if not self.latency_s:
            return {"p50": None, "p99": None, "count": 0}
        values = np.asarray(self.latency_s) * 1000.0
        return {"p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99)), "count": len(values)}

    def to_json(self) -> dict[str, object]:
        return {
            "observations": self.observations,
            "last_seq": self.last_seq,
            "last_session": self.last_session,
            "chunks_sent": self.chunks_sent,
            "safe_stops_sent": self.safe_stops_sent,
            "late_chunks_dropped": self.late_chunks_dropped,
            "rejected": dict(self.rejected),
            "rejected_total": sum(self.rejected.values()),
            "latency_ms": self.latency_ms(),
        }
