"""``doorpass gateway status``: ask the gateway serving a robot for its status over zenoh."""

from __future__ import annotations

import argparse
from typing import Any

from doorpass.errors import DoorpassError
from doorpass.wire import RobotKeys, SessionConfig, WireError, check_robot_id, decode_status, open_session


class StatusQueryError(DoorpassError):
    """No gateway of the robot answered, or its answer was refused."""


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Handler of ``doorpass gateway status``: the status of the gateway serving ``args.robot``."""
    robot_id = check_robot_id(args.robot)
    config = SessionConfig(connect=tuple(args.connect), file=args.config)
    session = open_session(config)
    try:
        for reply in session.get(RobotKeys(robot_id).status, timeout=args.wait_s):
            if reply.ok is None:
                continue
            try:
                return decode_status(reply.ok.payload.to_bytes())
            except WireError as error:
                raise StatusQueryError(f"the gateway of robot '{robot_id}' sent a status reply that is refused: {error}") from None
    finally:
        session.close()
    raise StatusQueryError(
        f"no gateway of robot '{robot_id}' answered a status query ({config.describe()}) within {args.wait_s:g} s"
    )
