"""The frame every wire message is: a fixed 16-byte prefix, a UTF-8 JSON header, raw payload bytes.

Prefix (little-endian, ``struct`` format ``<4sHBBII``)::

    offset size  field
    0      4     magic           b"DPSW"
    4      2     version         u16, 1
    6      1     kind            u8: 1 observation, 2 action chunk, 3 status
    7      1     flags           u8, 0 (reserved)
    8      4     header_length   u32, bytes of the JSON header that follows the prefix
    12     4     payload_length  u32, bytes of payload after the header

The whole message is exactly ``16 + header_length + payload_length`` bytes.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from typing import Any

from doorpass.wire.errors import WireError

MAGIC = b"DPSW"
VERSION = 1
OBSERVATION = 1
ACTION_CHUNK = 2
STATUS = 3
KIND_NAMES = {OBSERVATION: "observation", ACTION_CHUNK: "action chunk", STATUS: "status"}
PREFIX = struct.Struct("<4sHBBII")


@dataclass(frozen=True)
class Limits:
    """Size limits a decoder enforces before it parses anything, bytes."""

    max_header_bytes: int = 64 * 1024
    max_payload_bytes: int = 32 * 1024 * 1024

    @property
    def max_message_bytes(self) -> int:
        return PREFIX.size + self.max_header_bytes + self.max_payload_bytes


@dataclass(frozen=True)
class Frame:
    """A decoded frame: its kind, its header (a JSON object) and its payload."""

    kind: int
    header: dict[str, Any]
    payload: bytes


def encode_frame(kind: int, header: dict[str, Any], payload: bytes = b"") -> bytes:
    """The bytes of one message; ``header`` must be JSON-ready with finite numbers."""
    text = json.dumps(header, separators=(",", ":"), allow_nan=False).encode("utf-8")
    return PREFIX.pack(MAGIC, VERSION, kind, 0, len(text), len(payload)) + text + payload


def decode_frame(data: bytes, limits: Limits, expect_kind: int) -> Frame:
    """Parse ``data`` as a frame of kind ``expect_kind``; :class:`WireError` names what is wrong."""
    if len(data) > limits.max_message_bytes:
        raise WireError("too_large", f"message of {len(data)} bytes exceeds the limit of {limits.max_message_bytes}")
    if len(data) < PREFIX.size:
        raise WireError("truncated", f"message of {len(data)} bytes is shorter than the {PREFIX.size}-byte prefix")
    magic, version, kind, flags, header_length, payload_length = PREFIX.unpack_from(data)
    if magic != MAGIC:
        raise WireError("bad_magic", f"message starts with {magic!r}, not {MAGIC!r}")
    if version != VERSION:
        raise WireError("bad_version", f"protocol version {version}; this side speaks {VERSION}")
    if kind != expect_kind:
        name = KIND_NAMES.get(kind, f"unknown kind {kind}")
        raise WireError("wrong_kind", f"got a {name} message where a {KIND_NAMES[expect_kind]} belongs")
    if flags != 0:
        raise WireError("bad_header", f"prefix flags are {flags}; version {VERSION} requires 0")
    if header_length > limits.max_header_bytes:
        raise WireError("too_large", f"header of {header_length} bytes exceeds the limit of {limits.max_header_bytes}")
    if payload_length > limits.max_payload_bytes:
        raise WireError("too_large", f"payload of {payload_length} bytes exceeds the limit of {limits.max_payload_bytes}")
    end = PREFIX.size + header_length + payload_length
    if len(data) != end:
        which = "shorter" if len(data) < end else "longer"
        raise WireError("truncated", f"message is {len(data)} bytes, {which} than the {end} its prefix declares")
    header = _parse_header(bytes(data[PREFIX.size : PREFIX.size + header_length]))
    return Frame(kind, header, bytes(data[PREFIX.size + header_length : end]))


def _parse_header(raw: bytes) -> dict[str, Any]:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as error:
        raise WireError("bad_header", f"header is not UTF-8 (byte {error.start})") from None
    try:
        header = json.loads(text, parse_constant=_refuse_constant, object_pairs_hook=_unique_keys)
    except WireError:
        raise
    except (ValueError, RecursionError) as error:
        raise WireError("bad_header", f"header is not JSON: {error}") from None
    if not isinstance(header, dict):
        raise WireError("bad_header", f"header is a JSON {type(header).__name__}, not an object")
    return header


def _refuse_constant(name: str) -> Any:
    raise WireError("not_finite", f"header holds {name}, which JSON does not allow")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    result: dict[str, Any] = {}
    for key, value in pairs:
        if key in result:
            raise WireError("bad_header", f"header repeats the key {key!r}")
        result[key] = value
    return result
