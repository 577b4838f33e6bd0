"""The one error type of the wire: a refused message, with a reason code and a one-line message."""

from __future__ import annotations

from doorpass.errors import DoorpassError

REASONS: tuple[str, ...] = (
    "too_large",  # the message, its header or an image exceeds a size limit
    "truncated",  # shorter than its prefix says, or bytes after its end
    "bad_magic",  # does not start with the magic bytes
    "bad_version",  # a protocol version this side does not speak
    "wrong_kind",  # another message kind than the key carries
    "bad_header",  # the header is not a UTF-8 JSON object of the documented fields and types
    "bad_image",  # an image descriptor is inconsistent (encoding, offsets, lengths)
    "not_finite",  # a NaN or infinite number
    "out_of_range",  # a number beyond the documented sane bounds
    "bad_robot_id",  # the robot id breaks the id rule or is not the key's robot
    "missing_input",  # a camera or the privileged vector the model needs is absent
    "shape_mismatch",  # an image's height and width are not the model's
    "stale",  # the timestamp is older than the gateway's window, or ahead of its clock by as much
    "out_of_order",  # the sequence number does not increase
)
"""Every reason a message is refused for; the gateway's status counts refusals under these names."""


class WireError(DoorpassError):
    """A message was refused: ``reason`` is one of :data:`REASONS`, ``str(error)`` says what is wrong."""

    def __init__(self, reason: str, message: str) -> None:
        if reason not in REASONS:
            raise ValueError(f"unknown refusal reason {reason!r}")
        super().__init__(message)
        self.reason = reason
