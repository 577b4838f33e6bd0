"""The three wire messages: observation (robot -> gateway), action chunk (gateway -> robot), status.

Each is a :mod:`frame <doorpass.wire.frame>` whose JSON header has exactly the documented fields
(unknown or missing fields are refused); ``docs/protocol.md`` is the language-neutral description.
Decoding checks types, sizes, finiteness and the sane bounds of :mod:`doorpass.wire.bounds`, and
raises :class:`~doorpass.wire.errors.WireError` naming the first thing wrong.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from doorpass.layout import ACTION_NAMES, PRIVILEGED_NAMES, STATE_NAMES
from doorpass.wire.bounds import ACTION_BOUNDS, PRIVILEGED_BOUNDS, STATE_BOUNDS
from doorpass.wire.errors import WireError
from doorpass.wire.frame import ACTION_CHUNK, OBSERVATION, STATUS, Limits, decode_frame, encode_frame
from doorpass.wire.keys import ROBOT_ID

INT_MAX = 2**63 - 1
"""Largest integer a header field holds (every integer is 0 .. 2**63 - 1)."""
MAX_IMAGE_SIDE = 4096
"""Largest image height or width, pixels."""
MAX_CHUNK_ROWS = 1024
CAMERA_NAME = re.compile(r"^[A-Za-z0-9_]{1,64}$")
RGB8 = "rgb8"
"""The one image encoding: row-major (H, W, 3) uint8, R, G, B per pixel, no padding."""
DEFAULT_LIMITS = Limits()


@dataclass(frozen=True)
class EpisodeMark:
    """Where an observation sits: episode ``id`` (the robot's count), the ``seed`` the gateway seeds
    the policy's sampling noise with when the episode starts, and the control ``step`` (0 first)."""

    id: int
    seed: int
    step: int


@dataclass
class Observation:
    """One control step of one robot (robot -> gateway, key ``doorpass/<robot>/observation``).

    ``state`` (20,) float32 and ``privileged`` (16,) float32 or ``None``, layouts of
    :mod:`doorpass.layout`; ``images`` {camera: (H, W, 3) uint8}; ``stamp_ns`` the robot's clock when
    the observation was taken, ns since the Unix epoch; ``seq`` increases by at least 1 every message
    of one robot ``session`` (a number the robot draws anew at each start); ``request`` asks the
    gateway for a chunk answering this observation (or a newer one).
    """

    robot: str
    session: int
    seq: int
    stamp_ns: int
    episode: EpisodeMark
    request: bool
    state: np.ndarray
    privileged: np.ndarray | None = None
    images: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class Answered:
    """The observation a chunk answers: its robot session, sequence number, timestamp and episode step."""

    session: int
    seq: int
    stamp_ns: int
    episode: int
    step: int


@dataclass(frozen=True)
class ModelName:
    """The model that produced a chunk: registered ``name``, ``version`` and ``alias`` (``None``
    for a model served from a folder)."""

    name: str
    version: str | None
    alias: str | None


@dataclass
class ActionChunk:
    """Actions for the robot (gateway -> robot, key ``doorpass/<robot>/actions``).

    ``actions`` (N, 17) float32 in ``ACTION_NAMES`` order; row i is the action of control step
    ``answers.step + i``. A ``safe_stop`` chunk (``reason`` says why) has one row to hold until a
    normal chunk arrives, and ``answers`` is the last observation the gateway accepted, if any.
    """

    robot: str
    seq: int
    stamp_ns: int
    answers: Answered | None
    model: ModelName
    safe_stop: bool
    reason: str | None
    actions: np.ndarray


# --------------------------------------------------------------------------- encoding


def encode_observation(observation: Observation) -> bytes:
    """The message bytes of ``observation``."""
    images: dict[str, Any] = {}
    parts: list[bytes] = []
    offset = 0
    for camera, image in observation.images.items():
        image = np.ascontiguousarray(image)
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"image {camera!r} must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
        data = image.tobytes()
        images[camera] = {
            "height": int(image.shape[0]),
            "width": int(image.shape[1]),
            "encoding": RGB8,
            "offset": offset,
            "length": len(data),
        }
        parts.append(data)
        offset += len(data)
    privileged = observation.privileged
    header = {
        "robot": observation.robot,
        "session": int(observation.session),
        "seq": int(observation.seq),
        "stamp_ns": int(observation.stamp_ns),
        "episode": {
            "id": int(observation.episode.id),
            "seed": int(observation.episode.seed),
            "step": int(observation.episode.step),
        },
        "request": bool(observation.request),
        "state": _floats(observation.state),
        "privileged": None if privileged is None else _floats(privileged),
        "images": images,
    }
    return encode_frame(OBSERVATION, header, b"".join(parts))


def encode_chunk(chunk: ActionChunk) -> bytes:
    """The message bytes of ``chunk``."""
    answers = chunk.answers
    header = {
        "robot": chunk.robot,
        "seq": int(chunk.seq),
        "stamp_ns": int(chunk.stamp_ns),
        "answers": None
        if answers is None
        else {
            "session": answers.session,
            "seq": answers.seq,
            "stamp_ns": answers.stamp_ns,
            "episode": answers.episode,
            "step": answers.step,
        },
        "model": {"name": chunk.model.name, "version": chunk.model.version, "alias": chunk.model.alias},
        "safe_stop": bool(chunk.safe_stop),
        "reason": chunk.reason,
        "actions": [_floats(row) for row in np.asarray(chunk.actions, dtype=np.float32)],
    }
    return encode_frame(ACTION_CHUNK, header)


def encode_status(status: Mapping[str, Any]) -> bytes:
    """The message bytes of a status reply (``status`` is a JSON-ready object)."""
    return encode_frame(STATUS, dict(status))


def _floats(values: np.ndarray) -> list[float]:
    # float32 -> Python float is exact, and JSON keeps a double's shortest round-trip digits.
    return [float(v) for v in np.asarray(values, dtype=np.float32).reshape(-1)]


# --------------------------------------------------------------------------- decoding


def decode_observation(data: bytes, limits: Limits = DEFAULT_LIMITS) -> Observation:
    """Parse an observation message; :class:`WireError` names the first thing wrong."""
    frame = decode_frame(data, limits, OBSERVATION)
    h = _Fields(frame.header, "header")
    h.only("robot", "session", "seq", "stamp_ns", "episode", "request", "state", "privileged", "images")
    robot = h.robot_id("robot")
    session, seq, stamp_ns = h.integer("session"), h.integer("seq"), h.integer("stamp_ns")
    e = _Fields(h.object("episode"), "episode")
    e.only("id", "seed", "step")
    episode = EpisodeMark(e.integer("id"), e.integer("seed"), e.integer("step"))
    request = h.boolean("request")
    state = h.vector("state", STATE_BOUNDS, STATE_NAMES)
    privileged = h.vector("privileged", PRIVILEGED_BOUNDS, PRIVILEGED_NAMES) if h.value("privileged") is not None else None
    images = _images(h.object("images"), frame.payload)
    return Observation(robot, session, seq, stamp_ns, episode, request, state, privileged, images)


def decode_chunk(data: bytes, limits: Limits = DEFAULT_LIMITS) -> ActionChunk:
    """Parse an action chunk message; :class:`WireError` names the first thing wrong."""
    frame = decode_frame(data, limits, ACTION_CHUNK)
    if frame.payload:
        raise WireError("truncated", f"an action chunk has no payload, this one has {len(frame.payload)} bytes")
    h = _Fields(frame.header, "header")
    h.only("robot", "seq", "stamp_ns", "answers", "model", "safe_stop", "reason", "actions")
    robot = h.robot_id("robot")
    seq, stamp_ns = h.integer("seq"), h.integer("stamp_ns")
    answers = None
    if h.value("answers") is not None:
        a = _Fields(h.object("answers"), "answers")
        a.only("session", "seq", "stamp_ns", "episode", "step")
        answers = Answered(a.integer("session"), a.integer("seq"), a.integer("stamp_ns"), a.integer("episode"), a.integer("step"))
    m = _Fields(h.object("model"), "model")
    m.only("name", "version", "alias")
    model = ModelName(m.text("name"), m.optional_text("version"), m.optional_text("alias"))
    safe_stop = h.boolean("safe_stop")
    reason = h.optional_text("reason")
    rows = h.value("actions")
    if not isinstance(rows, list) or not 1 <= len(rows) <= MAX_CHUNK_ROWS:
        raise WireError("bad_header", f"actions must be a list of 1 to {MAX_CHUNK_ROWS} rows")
    actions = np.stack([_vector(row, f"actions[{i}]", ACTION_BOUNDS, ACTION_NAMES) for i, row in enumerate(rows)])
    return ActionChunk(robot, seq, stamp_ns, answers, model, safe_stop, reason, actions)


def decode_status(data: bytes, limits: Limits = DEFAULT_LIMITS) -> dict[str, Any]:
    """Parse a status reply: its JSON object."""
    frame = decode_frame(data, limits, STATUS)
    if frame.payload:
        raise WireError("truncated", f"a status message has no payload, this one has {len(frame.payload)} bytes")
    return frame.header


def asks_every_step(status: Mapping[str, Any]) -> bool:
    """Whether a robot served by the gateway whose status this is asks for a chunk at every step:
    its model averages a new chunk every step (ACT's temporal ensembling; ``docs/protocol.md``)."""
    return status.get("model", {}).get("temporal_ensemble_coeff") is not None


class _Fields:
    """Typed access to one JSON object's fields; every failure is a :class:`WireError`."""

    def __init__(self, values: dict[str, Any], where: str) -> None:
        self.values, self.where = values, where

    def only(self, *names: str) -> None:
        unknown = sorted(set(self.values) - set(names))
        if unknown:
            raise WireError("bad_header", f"{self.where} has unknown field {unknown[0]!r}")
        missing = [n for n in names if n not in self.values]
        if missing:
            raise WireError("bad_header", f"{self.where} lacks field {missing[0]!r}")

    def value(self, name: str) -> Any:
        return self.values[name]

    def integer(self, name: str) -> int:
        value = self.values[name]
        if isinstance(value, bool) or not isinstance(value, int):
            raise WireError("bad_header", f"{self.where}.{name} must be an integer, got {type(value).__name__}")
        if not 0 <= value <= INT_MAX:
            raise WireError("out_of_range", f"{self.where}.{name} = {value} is outside 0 .. 2**63 - 1")
        return value

    def boolean(self, name: str) -> bool:
        value = self.values[name]
        if not isinstance(value, bool):
            raise WireError("bad_header", f"{self.where}.{name} must be true or false, got {type(value).__name__}")
        return value

    def text(self, name: str) -> str:
        value = self.values[name]
        if not isinstance(value, str) or not 1 <= len(value) <= 256:
            raise WireError("bad_header", f"{self.where}.{name} must be a string of 1 to 256 characters")
        return value

    def optional_text(self, name: str) -> str | None:
        return None if self.values[name] is None else self.text(name)

    def robot_id(self, name: str) -> str:
        value = self.values[name]
        if not isinstance(value, str) or not ROBOT_ID.match(value):
            raise WireError("bad_robot_id", f"{self.where}.{name} {value!r} is not a robot id (1-64 of A-Z a-z 0-9 _ -)")
        return value

    def object(self, name: str) -> dict[str, Any]:
        value = self.values[name]
        if not isinstance(value, dict):
            raise WireError("bad_header", f"{self.where}.{name} must be an object, got {type(value).__name__}")
        return value

    def vector(self, name: str, bounds: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
        return _vector(self.values[name], f"{self.where}.{name}", bounds, names)


def _vector(value: Any, where: str, bounds: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """(n,) float32 from a JSON list of n numbers within ``bounds`` (n, 2)."""
    n = len(names)
    if not isinstance(value, list) or len(value) != n:
        raise WireError("bad_header", f"{where} must be a list of {n} numbers")
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
        raise WireError("bad_header", f"{where} must hold only numbers")
    wide = np.asarray(value, dtype=np.float64)
    with np.errstate(over="ignore"):  # beyond float32 becomes inf, refused just below
        result = wide.astype(np.float32)
    bad = ~np.isfinite(result)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise WireError("not_finite", f"{where}[{i}] ({names[i]}) is not a finite float32")
    outside = (result < bounds[:, 0]) | (result > bounds[:, 1])
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        low, high = bounds[i]
        raise WireError("out_of_range", f"{where}[{i}] ({names[i]}) = {wide[i]:g} is outside {low:g} .. {high:g}")
    return result


def _images(descriptors: dict[str, Any], payload: bytes) -> dict[str, np.ndarray]:
    """{camera: (H, W, 3) uint8} from the header's image descriptors and the payload they tile."""
    spans: list[tuple[int, int, str]] = []
    shapes: dict[str, tuple[int, int]] = {}
    for camera, descriptor in descriptors.items():
        if not CAMERA_NAME.match(camera):
            raise WireError("bad_image", f"camera name {camera!r} must be 1-64 of A-Z a-z 0-9 _")
        if not isinstance(descriptor, dict):
            raise WireError("bad_image", f"images.{camera} must be an object")
        d = _Fields(descriptor, f"images.{camera}")
        d.only("height", "width", "encoding", "offset", "length")
        if d.value("encoding") != RGB8:
            raise WireError("bad_image", f"images.{camera}.encoding is {d.value('encoding')!r}; only {RGB8!r} is spoken")
        height, width, offset, length = d.integer("height"), d.integer("width"), d.integer("offset"), d.integer("length")
        if not (1 <= height <= MAX_IMAGE_SIDE and 1 <= width <= MAX_IMAGE_SIDE):
            raise WireError("too_large", f"images.{camera} is {height}x{width}; each side must be 1 .. {MAX_IMAGE_SIDE}")
        if length != height * width * 3:
            raise WireError("bad_image", f"images.{camera}.length is {length}; {height}x{width} rgb8 takes {height * width * 3}")
        spans.append((offset, length, camera))
        shapes[camera] = (height, width)
    position = 0
    for offset, length, camera in sorted(spans):
        if offset != position:
            raise WireError("bad_image", f"images.{camera}.offset is {offset}; the images must tile the payload, next byte is {position}")
        position += length
    if position != len(payload):
        raise WireError("bad_image", f"the images take {position} bytes of a {len(payload)}-byte payload")
    buffer = bytearray(payload)  # writable, so tensors can share it without a copy
    return {
        camera: np.frombuffer(buffer, np.uint8, count=length, offset=offset).reshape(*shapes[camera], 3)
        for offset, length, camera in spans
    }
