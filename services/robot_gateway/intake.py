"""Which observations the gateway takes: its robot's, fresh, in order, with what the model needs.

The codec (:mod:`doorpass.wire`) refuses what is malformed or out of range; :class:`ObservationGate`
adds what only the gateway knows: the robot it serves, the model's cameras and image size, its clock,
and the sequence numbers it has seen.
"""

from __future__ import annotations

from dataclasses import dataclass

from doorpass.wire import Limits, Observation, WireError


@dataclass(frozen=True)
class ModelInputs:
    """What the served model reads from an observation: ``cameras`` of ``image_shape`` (H, W) pixels,
    and the privileged vector when ``use_privileged``."""

    cameras: tuple[str, ...]
    image_shape: tuple[int, int]
    use_privileged: bool

    @classmethod
    def of(cls, config) -> ModelInputs:
        """From a :class:`doorpass.policy.config.PolicyConfig`."""
        return cls(tuple(config.cameras), (int(config.image_shape[0]), int(config.image_shape[1])), bool(config.use_privileged))

    def limits(self) -> Limits:
        """Size limits of an observation for this model: its frames and nothing more in the payload."""
        height, width = self.image_shape
        return Limits(max_payload_bytes=len(self.cameras) * height * width * 3)

    def to_json(self) -> dict[str, object]:
        return {"cameras": list(self.cameras), "image_shape": list(self.image_shape), "use_privileged": self.use_privileged}

    def check(self, observation: Observation) -> None:
        """:class:`WireError` unless ``observation`` carries what the model reads."""
        for camera in self.cameras:
            image = observation.images.get(camera)
            if image is None:
                raise WireError("missing_input", f"the model reads camera {camera!r}, which the observation lacks")
            if tuple(image.shape[:2]) != self.image_shape:
                h, w = self.image_shape
                raise WireError(
                    "shape_mismatch", f"camera {camera!r} is {image.shape[0]}x{image.shape[1]}; the model takes {h}x{w}"
                )
        if self.use_privileged and observation.privileged is None:
            raise WireError("missing_input", "the model reads the privileged vector, which the observation lacks")


class ObservationGate:
    """Admits one robot's observations in order and fresh.

    Args:
        robot_id: the robot served; other ids are refused (``bad_robot_id``).
        window_ns: an observation older than this (or stamped this far ahead of the gateway's clock)
            is ``stale``.

    Sequence numbers must increase within a robot session. An observation of another session is
    taken (and starts the sequence anew) only when it is newer than the last one taken: a robot
    that restarts draws a new session, and its clock has moved on.
    """

    def __init__(self, robot_id: str, window_ns: int) -> None:
        self.robot_id = robot_id
        self.window_ns = window_ns
        self.session: int | None = None
        self.last_seq = -1
        self.last_stamp_ns = -1

    def admit(self, observation: Observation, now_ns: int, inputs: ModelInputs) -> None:
        """Take ``observation`` or raise :class:`WireError` with the reason; state moves only when taken."""
        if observation.robot != self.robot_id:
            raise WireError("bad_robot_id", f"observation of robot {observation.robot!r} on the keys of {self.robot_id!r}")
        age_ms = (now_ns - observation.stamp_ns) / 1e6
        if age_ms > self.window_ns / 1e6:
            raise WireError("stale", f"observation {observation.seq} is {age_ms:.0f} ms old (window {self.window_ns / 1e6:.0f} ms)")
        if -age_ms > self.window_ns / 1e6:
            raise WireError("stale", f"observation {observation.seq} is stamped {-age_ms:.0f} ms ahead of the gateway's clock")
        if observation.session == self.session:
            if observation.seq <= self.last_seq:
                raise WireError("out_of_order", f"sequence number {observation.seq} after {self.last_seq}")
        elif observation.stamp_ns <= self.last_stamp_ns:
            raise WireError(
                "out_of_order", f"session {observation.session} is older than session {self.session} (timestamp {observation.stamp_ns})"
            )
        inputs.check(observation)
        self.session = observation.session
        self.last_seq = observation.seq
        self.last_stamp_ns = observation.stamp_ns
