"""Zenoh key expressions of one robot: everything lives under ``doorpass/<robot_id>/``.

``docs/protocol.md`` lists who publishes, subscribes, queries and holds each key.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from doorpass.wire.errors import WireError

ROOT = "doorpass"
ROBOT_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
"""Robot ids: 1-64 letters, digits, ``_`` or ``-`` (nothing zenoh reads as a wildcard or separator)."""


def check_robot_id(robot_id: str) -> str:
    """``robot_id`` unchanged, or :class:`WireError` (reason ``bad_robot_id``) naming the rule."""
    if not isinstance(robot_id, str) or not ROBOT_ID.match(robot_id):
        raise WireError("bad_robot_id", f"robot id {robot_id!r} must be 1-64 letters, digits, '_' or '-'")
    return robot_id


@dataclass(frozen=True)
class RobotKeys:
    """The keys of robot ``robot_id``."""

    robot_id: str

    def __post_init__(self) -> None:
        check_robot_id(self.robot_id)

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.robot_id}"

    @property
    def observation(self) -> str:
        """The robot publishes one observation message here every control step."""
        return f"{self.prefix}/observation"

    @property
    def actions(self) -> str:
        """The gateway publishes action chunks (and safe stops) here."""
        return f"{self.prefix}/actions"

    @property
    def status(self) -> str:
        """The gateway's queryable: a ``get`` here is answered with one status message."""
        return f"{self.prefix}/status"

    @property
    def gateway_alive(self) -> str:
        """Liveliness token held by the one gateway serving this robot."""
        return f"{self.prefix}/alive/gateway"

    @property
    def robot_alive(self) -> str:
        """Liveliness token held by the robot while it runs."""
        return f"{self.prefix}/alive/robot"
