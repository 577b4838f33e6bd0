"""Zenoh sessions for the wire: explicit endpoints, multicast scouting off, a config file for the rest.

A JSON5 file (``--config``) carries whatever else a deployment needs (TLS certificates, access
control, other transports); the command-line endpoints, when given, replace the file's.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from doorpass.errors import DoorpassError

DEFAULT_GATEWAY_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where a gateway listens when neither an endpoint nor a config file is given."""


class SessionError(DoorpassError):
    """A zenoh session cannot be configured or opened (bad endpoint, port in use, bad config file)."""


@dataclass(frozen=True)
class SessionConfig:
    """How to open one zenoh session.

    ``listen``/``connect``: zenoh endpoints (``tcp/127.0.0.1:7447``, ``tls/host:7447``); ``file``: a
    zenoh JSON5 config read first, whose endpoints the given ones replace.
    """

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    file: Path | None = None
    default_listen: tuple[str, ...] = field(default=(), compare=False)
    """Listen here when neither endpoints nor a file are given (the gateway's default)."""

    def build(self):
        """The :class:`zenoh.Config`."""
        import zenoh

        try:
            config = zenoh.Config.from_file(str(self.file)) if self.file is not None else zenoh.Config()
        except (zenoh.ZError, OSError, ValueError) as error:
            raise SessionError(f"--config {self.file}: {_short(error)}") from None
        listen = self.listen
        if not listen and not self.connect and self.file is None:
            listen = self.default_listen
        try:
            if config.get_json("scouting/multicast/enabled") is None:
                config.insert_json5("scouting/multicast/enabled", "false")
            if listen or (self.file is None and self.connect):
                # A connecting peer opens no port of its own unless told to.
                config.insert_json5("listen/endpoints", json.dumps(list(listen)))
            if self.connect:
                config.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        except zenoh.ZError as error:
            raise SessionError(f"bad zenoh endpoint: {_short(error)}") from None
        return config

    def describe(self) -> str:
        """``listen tcp/...``, ``connect tcp/...`` or ``config FILE`` for messages."""
        parts = [f"listen {e}" for e in self.listen or (() if self.connect or self.file else self.default_listen)]
        parts += [f"connect {e}" for e in self.connect]
        if self.file is not None:
            parts.append(f"config {self.file}")
        return ", ".join(parts) or "zenoh defaults"


def open_session(config: SessionConfig):
    """An open :class:`zenoh.Session`; :class:`SessionError` says why not (a port in use, ...)."""
    import zenoh

    built = config.build()
    try:
        return zenoh.open(built)
    except zenoh.ZError as error:
        raise SessionError(f"cannot open a zenoh session ({config.describe()}): {_short(error)}") from None


def declare_control_publisher(session, key: str):
    """A publisher of observations or chunks on ``key`` with the protocol's quality of service:
    reliable and blocking under congestion, priority *interactive high*, *express* (no batching)."""
    import zenoh

    return session.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        priority=zenoh.Priority.INTERACTIVE_HIGH,
        express=True,
    )


def _short(error: BaseException) -> str:
    """Zenoh's message without its source locations (``... at /path/file.rs:61.``)."""
    lines = str(error).strip().splitlines()
    text = re.sub(r" at /\S+?\.rs:\d+\.?", "", lines[0]) if lines else ""
    wrapped = re.search(r'msg: "(.*?)"', text)  # Json5Err(Message { msg: "...", location: ... })
    return (wrapped.group(1) if wrapped else text).strip() or type(error).__name__
