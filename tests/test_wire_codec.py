"""The wire codec: messages survive a round trip exactly, and every malformed one is refused by name."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from doorpass.wire import (
    ActionChunk,
    Answered,
    EpisodeMark,
    Limits,
    ModelName,
    Observation,
    RobotKeys,
    WireError,
    decode_chunk,
    decode_observation,
    decode_status,
    encode_chunk,
    encode_observation,
    encode_status,
    hold_action,
)
from doorpass.wire.frame import PREFIX
from doorpass.layout import PRIVILEGED_NAMES, STATE_NAMES


def observation(**changes) -> Observation:
    rng = np.random.default_rng(0)
    fields = dict(
        robot="r1",
        session=123456789,
        seq=41,
        stamp_ns=1_765_000_000_000_000_000,
        episode=EpisodeMark(2, 441693451, 17),
        request=True,
        state=rng.uniform(0.0, 0.9, 20).astype(np.float32),
        privileged=rng.uniform(0.0, 0.9, len(PRIVILEGED_NAMES)).astype(np.float32),
        images={
            "head": rng.integers(0, 256, (6, 8, 3), dtype=np.uint8),
            "left_wrist": rng.integers(0, 256, (6, 8, 3), dtype=np.uint8),
        },
    )
    fields.update(changes)
    return Observation(**fields)


def reframe(message: bytes, edit) -> bytes:
    """``message`` with its JSON header passed through ``edit(header) -> header``."""
    _, version, kind, flags, header_length, payload_length = PREFIX.unpack_from(message)
    header = json.loads(message[PREFIX.size : PREFIX.size + header_length])
    payload = message[PREFIX.size + header_length :]
    text = json.dumps(edit(header)).encode()
    return PREFIX.pack(b"DPSW", version, kind, flags, len(text), len(payload)) + text + payload


def refused(reason: str, message: bytes, limits: Limits = Limits()) -> str:
    with pytest.raises(WireError) as caught:
        decode_observation(message, limits)
    assert caught.value.reason == reason, str(caught.value)
    return str(caught.value)


def test_an_observation_survives_the_round_trip_bit_for_bit():
    sent = observation()
    got = decode_observation(encode_observation(sent))
    assert (got.robot, got.session, got.seq, got.stamp_ns, got.episode, got.request) == (
        sent.robot, sent.session, sent.seq, sent.stamp_ns, sent.episode, sent.request
    )
    assert got.state.dtype == np.float32 and np.array_equal(got.state, sent.state)
    assert np.array_equal(got.privileged, sent.privileged)
    assert set(got.images) == set(sent.images)
    for camera, image in sent.images.items():
        assert got.images[camera].dtype == np.uint8 and np.array_equal(got.images[camera], image)
        assert got.images[camera].flags.writeable
    bare = decode_observation(encode_observation(observation(privileged=None, images={})))
    assert bare.privileged is None and bare.images == {}


def test_a_chunk_and_a_status_survive_the_round_trip():
    actions = np.random.default_rng(1).uniform(0, 1, (8, 17)).astype(np.float32)
    sent = ActionChunk("r1", 5, 99, Answered(7, 41, 98, 2, 17), ModelName("m", "3", "production"), False, None, actions)
    got = decode_chunk(encode_chunk(sent))
    assert (got.robot, got.seq, got.stamp_ns, got.answers, got.model, got.safe_stop, got.reason) == (
        "r1", 5, 99, Answered(7, 41, 98, 2, 17), ModelName("m", "3", "production"), False, None
    )
    assert got.actions.dtype == np.float32 and np.array_equal(got.actions, actions)
    stop = ActionChunk("r1", 6, 100, None, ModelName("m", None, None), True, "watchdog", actions[:1])
    assert decode_chunk(encode_chunk(stop)).answers is None
    status = {"robot": "r1", "rejected": {"stale": 3}, "latency_ms": {"p50": 1.5}}
    assert decode_status(encode_status(status)) == status


def test_the_prefix_is_checked_before_anything_is_parsed():
    good = encode_observation(observation())
    refused("truncated", good[:10])
    refused("truncated", good[:-1])
    refused("truncated", good + b"\0")
    refused("bad_magic", b"XXXX" + good[4:])
    refused("bad_version", good[:4] + struct.pack("<H", 2) + good[6:])
    refused("wrong_kind", good[:6] + bytes([2]) + good[7:])
    refused("bad_header", good[:7] + bytes([1]) + good[8:])
    assert "exceeds" in refused("too_large", good, Limits(max_payload_bytes=100))
    refused("too_large", good, Limits(max_header_bytes=100))
    with pytest.raises(WireError) as caught:
        decode_chunk(good)
    assert caught.value.reason == "wrong_kind"


@pytest.mark.parametrize(
    "reason, edit, says",
    [
        ("bad_header", lambda h: {**h, "extra": 1}, "unknown field 'extra'"),
        ("bad_header", lambda h: {k: v for k, v in h.items() if k != "seq"}, "lacks field 'seq'"),
        ("bad_header", lambda h: {**h, "seq": 1.5}, "seq must be an integer"),
        ("bad_header", lambda h: {**h, "seq": True}, "seq must be an integer"),
        ("bad_header", lambda h: {**h, "request": 1}, "request must be true or false"),
        ("bad_header", lambda h: {**h, "state": h["state"][:19]}, "list of 20 numbers"),
        ("bad_header", lambda h: {**h, "state": ["0"] * 20}, "only numbers"),
        ("bad_header", lambda h: {**h, "episode": {"id": 0, "seed": 0}}, "episode lacks field 'step'"),
        ("out_of_range", lambda h: {**h, "seq": -1}, "outside 0 .. 2**63 - 1"),
        ("out_of_range", lambda h: {**h, "stamp_ns": 2**64}, "outside 0 .. 2**63 - 1"),
        ("out_of_range", lambda h: {**h, "state": [0.0] * 5 + [3.0] + [0.0] * 14}, "(lift) = 3 is outside"),
        ("out_of_range", lambda h: {**h, "privileged": [9.0] + [0.0] * (len(PRIVILEGED_NAMES) - 1)}, "(door_angle)"),
        ("not_finite", lambda h: {**h, "state": [1e39] + [0.0] * 19}, "(odom_x) is not a finite float32"),
        ("bad_robot_id", lambda h: {**h, "robot": "r/1"}, "not a robot id"),
        ("bad_image", lambda h: {**h, "images": {**h["images"], "head": {**h["images"]["head"], "encoding": "bgr8"}}}, "only 'rgb8'"),
        ("bad_image", lambda h: {**h, "images": {**h["images"], "head": {**h["images"]["head"], "length": 10}}}, "takes 144"),
        ("bad_image", lambda h: {**h, "images": {**h["images"], "head": {**h["images"]["head"], "offset": 144}}}, "tile the payload"),
        ("bad_image", lambda h: {**h, "images": {"head": h["images"]["head"]}}, "of a 288-byte payload"),
        ("bad_image", lambda h: {**h, "images": {**h["images"], "he ad": h["images"]["head"]}}, "camera name"),
        ("too_large", lambda h: {**h, "images": {**h["images"], "head": {**h["images"]["head"], "height": 5000}}}, "each side"),
    ],
)
def test_each_malformed_header_is_refused_naming_what_is_wrong(reason, edit, says):
    message = refused(reason, reframe(encode_observation(observation()), edit))
    assert says in message


def test_json_that_is_not_plain_json_is_refused():
    good = encode_observation(observation(images={}))
    _, version, kind, flags, header_length, _ = PREFIX.unpack_from(good)
    text = good[PREFIX.size :].decode()

    def framed(header: bytes) -> bytes:
        return PREFIX.pack(b"DPSW", version, kind, flags, len(header), 0) + header

    assert "NaN" in refused("not_finite", framed(text.replace('"seq":41', '"seq":NaN').encode()))
    assert "repeats" in refused("bad_header", framed(text.replace('"seq":41', '"seq":41,"seq":42').encode()))
    assert "not UTF-8" in refused("bad_header", framed(b'{"robot":"\xff"}'))
    assert "not JSON" in refused("bad_header", framed(b"{robot: 1}"))
    assert "not an object" in refused("bad_header", framed(b"[1, 2]"))


def test_a_chunk_with_actions_beyond_the_sane_bounds_is_refused():
    actions = np.zeros((2, 17), np.float32)
    actions[1, 2] = 5.0  # lift 5 m
    chunk = ActionChunk("r1", 0, 0, None, ModelName("m", None, None), False, None, actions)
    with pytest.raises(WireError, match=r"actions\[1\]\[2\] \(lift\)"):
        decode_chunk(encode_chunk(chunk))
    actions[1, 2] = 0.3
    actions[0, 9] = 1.5  # left gripper: a measurement may pass the travel, a command may not
    chunk = ActionChunk("r1", 0, 0, None, ModelName("m", None, None), False, None, actions)
    with pytest.raises(WireError, match=r"actions\[0\]\[9\] \(left_gripper\)"):
        decode_chunk(encode_chunk(chunk))


def test_keys_and_robot_ids():
    keys = RobotKeys("arm-7_b")
    assert keys.observation == "doorpass/arm-7_b/observation"
    assert keys.gateway_alive == "doorpass/arm-7_b/alive/gateway"
    for bad in ("", "a/b", "a*", "x" * 65):
        with pytest.raises(WireError, match="robot id"):
            RobotKeys(bad)


def test_the_hold_action_stops_the_base_and_holds_positions_and_grippers():
    state = np.arange(20, dtype=np.float32) / 10
    last = np.full(17, 0.5, np.float32)
    last[9], last[16] = 0.9, 0.1
    hold = hold_action(state, last)
    assert hold[0] == 0 and hold[1] == 0
    assert hold[2] == state[5]  # lift
    assert np.array_equal(hold[3:9], state[6:12]) and np.array_equal(hold[10:16], state[13:19])
    assert (hold[9], hold[16]) == (np.float32(0.9), np.float32(0.1))
    measured = hold_action(state, None)
    assert (measured[9], measured[16]) == (state[12], state[19])


def test_every_measurement_of_the_experts_reference_episode_passes_the_codec():
    """The sane bounds hold what the simulated robot measures in a whole successful episode,
    including the open right hand that the door leaf presses past the fingers' travel."""
    recorded = np.load(Path(__file__).parent / "data" / "pinned" / "expert.npz", allow_pickle=False)
    states, privileged = recorded["state"], recorded["privileged"]
    right_gripper = states[:, STATE_NAMES.index("right_gripper")]
    # past the open end of the travel (0): -0.05 here, -0.65 seen where the leaf pressed the hand
    assert right_gripper.min() < -0.03, "the episode must reach the fingers' overtravel this test is about"
    for step, (state, world) in enumerate(zip(states, privileged, strict=True)):
        message = observation(seq=step, state=state, privileged=world)
        decoded = decode_observation(encode_observation(message))
        assert np.array_equal(decoded.state, state) and np.array_equal(decoded.privileged, world)
