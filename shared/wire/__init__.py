"""The wire between robots and the gateway: message codec, key names, zenoh sessions.

Language-neutral and pickle-free; ``docs/protocol.md`` describes it for any implementation.
"""

from doorpass.wire.errors import REASONS, WireError
from doorpass.wire.frame import Limits
from doorpass.wire.hold import hold_action
from doorpass.wire.keys import RobotKeys, check_robot_id
from doorpass.wire.messages import (
    ActionChunk,
    Answered,
    EpisodeMark,
    ModelName,
    Observation,
    asks_every_step,
    decode_chunk,
    decode_observation,
    decode_status,
    encode_chunk,
    encode_observation,
    encode_status,
)
from doorpass.wire.session import (
    DEFAULT_GATEWAY_ENDPOINT,
    SessionConfig,
    SessionError,
    declare_control_publisher,
    open_session,
)

__all__ = [
    "REASONS", "WireError", "Limits", "hold_action", "RobotKeys", "check_robot_id",
    "ActionChunk", "Answered", "EpisodeMark", "ModelName", "Observation", "asks_every_step",
    "decode_chunk", "decode_observation", "decode_status", "encode_chunk", "encode_observation", "encode_status",
    "DEFAULT_GATEWAY_ENDPOINT", "SessionConfig", "SessionError", "declare_control_publisher", "open_session",
]
