"""The robot gateway as a real ``doorpass gateway serve`` process on loopback zenoh.

One gateway serves a tiny visual model (three 24x32 cameras) for the whole module; every test
talks to it as a robot would, through its own zenoh session and a robot session number of its own.
"""

from __future__ import annotations

import json
import queue
import struct
import subprocess
import time

import numpy as np
import pytest

from doorpass.layout import PRIVILEGED_NAMES
from doorpass.services.robot_gateway.watchdog import OVERDUE, SILENCE, Watchdog
from doorpass.wire import EpisodeMark, Observation, decode_chunk, decode_status, encode_observation
from doorpass.wire.frame import PREFIX
from wire_support import (
    GatewayProcess,
    doorpass_command,
    endpoint,
    make_certificates,
    quiet_env,
    save_tiny_model,
    tls_config,
    zenoh_session,
)

ROBOT = "gw-test"
WATCHDOG_MS = 1000
CAMERAS = ("head", "left_wrist", "right_wrist")
IMAGE = (24, 32)


@pytest.fixture(scope="module")
def gateway(tmp_path_factory):
    folder = tmp_path_factory.mktemp("gateway")
    model = save_tiny_model(folder / "model", "diffusion")
    process = GatewayProcess(model, ROBOT, folder, ["--watchdog-ms", str(WATCHDOG_MS)])
    try:
        process.wait_ready()
        yield process
    finally:
        process.kill()


class Robot:
    """A robot's session for the tests: publishes with the project's codec, collects chunks."""

    def __init__(self, port: int, session: int, robot: str = ROBOT, cameras: tuple[str, ...] = CAMERAS) -> None:
        self.zenoh = zenoh_session(port)
        self.session = session
        self.robot, self.cameras = robot, cameras
        self.chunks: queue.Queue = queue.Queue()
        self._subscriber = self.zenoh.declare_subscriber(
            f"doorpass/{robot}/actions", lambda sample: self.chunks.put(decode_chunk(sample.payload.to_bytes()))
        )
        import zenoh

        self.publisher = self.zenoh.declare_publisher(
            f"doorpass/{robot}/observation", congestion_control=zenoh.CongestionControl.BLOCK
        )
        time.sleep(0.5)  # let the declarations reach the gateway

    def observation(self, seq: int, request: bool, **changes) -> Observation:
        rng = np.random.default_rng(seq)
        fields = dict(
            robot=self.robot, session=self.session, seq=seq, stamp_ns=time.time_ns(), episode=EpisodeMark(0, 7, seq),
            request=request, state=rng.uniform(0.0, 0.5, 20).astype(np.float32), privileged=None,
            images={c: rng.integers(0, 256, (*IMAGE, 3), dtype=np.uint8) for c in self.cameras},
        )
        fields.update(changes)
        return Observation(**fields)

    def send(self, message: bytes) -> None:
        self.publisher.put(message)

    def chunk_for(self, seq: int, timeout_s: float = 30.0, safe_stop: bool = False):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                chunk = self.chunks.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                break
            if chunk.safe_stop == safe_stop and chunk.answers is not None and chunk.answers.session == self.session and chunk.answers.seq == seq:
                return chunk
        raise AssertionError(f"no {'safe stop' if safe_stop else 'chunk'} answered observation {seq}")

    def status(self) -> dict:
        replies = list(self.zenoh.get(f"doorpass/{self.robot}/status", timeout=5.0))
        return decode_status(replies[0].ok.payload.to_bytes())

    def status_until(self, check, timeout_s: float = 60.0) -> dict:
        """Poll the status until ``check(status)`` holds; fail with the last status after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while not check(status := self.status()):
            assert time.monotonic() < deadline, status
            time.sleep(0.3)
        return status

    def version_serving(self, seq: int) -> str:
        """Request a chunk for a state model's observation ``seq``; the model version that answered."""
        observation = self.observation(seq, True, privileged=np.zeros(len(PRIVILEGED_NAMES), np.float32))
        self.send(encode_observation(observation))
        return self.chunk_for(seq).model.version

    def close(self) -> None:
        self.zenoh.close()


def test_a_client_written_from_the_protocol_page_alone_gets_a_chunk(gateway):
    """Plain zenoh, json, struct and numpy, as docs/protocol.md describes the wire; no doorpass code."""
    import zenoh

    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{gateway.port}"]))
    session = zenoh.open(config)
    try:
        def frame(kind: int, header: dict, payload: bytes = b"") -> bytes:
            text = json.dumps(header).encode("utf-8")
            return struct.pack("<4sHBBII", b"DPSW", 1, kind, 0, len(text), len(payload)) + text + payload

        def unframe(data: bytes) -> tuple[int, dict, bytes]:
            magic, version, kind, flags, header_length, payload_length = struct.unpack_from("<4sHBBII", data)
            assert (magic, version, flags) == (b"DPSW", 1, 0) and len(data) == 16 + header_length + payload_length
            return kind, json.loads(data[16 : 16 + header_length].decode("utf-8")), data[16 + header_length :]

        kind, status, _ = unframe(list(session.get(f"doorpass/{ROBOT}/status", timeout=5.0))[0].ok.payload.to_bytes())
        assert kind == 3
        height, width = status["model"]["image_shape"]
        chunks: queue.Queue = queue.Queue()
        session.declare_subscriber(f"doorpass/{ROBOT}/actions", lambda s: chunks.put(unframe(s.payload.to_bytes())))
        time.sleep(0.5)
        images, payload = {}, b""
        for camera in status["model"]["cameras"]:
            pixels = np.full((height, width, 3), 128, dtype=np.uint8).tobytes()
            images[camera] = {"height": height, "width": width, "encoding": "rgb8", "offset": len(payload), "length": len(pixels)}
            payload += pixels
        state = [0.0] * 5 + [0.25] + [0.1] * 14
        header = {
            "robot": ROBOT, "session": 99, "seq": 1, "stamp_ns": time.time_ns(),
            "episode": {"id": 0, "seed": 3, "step": 0}, "request": True,
            "state": state, "privileged": None, "images": images,
        }
        session.put(f"doorpass/{ROBOT}/observation", frame(1, header, payload))
        deadline = time.monotonic() + 30
        while True:
            kind, chunk, payload = chunks.get(timeout=max(0.01, deadline - time.monotonic()))
            if not chunk["safe_stop"] and chunk["answers"] and chunk["answers"]["session"] == 99:
                break
        assert kind == 2 and payload == b""
        assert chunk["answers"]["seq"] == 1 and chunk["answers"]["step"] == 0
        assert len(chunk["actions"]) == status["model"]["n_action_steps"]
        assert all(len(row) == 17 and all(np.isfinite(row)) for row in chunk["actions"])
        assert chunk["model"]["name"] == "model"
    finally:
        session.close()


def _fuzz(robot: Robot, rng: np.random.Generator, base: bytes) -> tuple[list[bytes], dict[str, int]]:
    """Malformed messages that the decoder refuses whenever they arrive, with their expected reasons."""
    messages: list[bytes] = []
    expected: dict[str, int] = {}

    def add(reason: str, message: bytes) -> None:
        messages.append(message)
        expected[reason] = expected.get(reason, 0) + 1

    _, version, kind, flags, header_length, payload_length = PREFIX.unpack_from(base)
    header = base[16 : 16 + header_length]
    payload = base[16 + header_length :]
    for i in range(10_400):
        choice = i % 13
        if choice == 0:
            add("bad_magic", b"X" + rng.bytes(int(rng.integers(15, 300))))
        elif choice == 1:
            add("truncated", rng.bytes(int(rng.integers(0, 16))))
        elif choice == 2:
            add("truncated", base[: int(rng.integers(16, len(base) - 1))])
        elif choice == 3:
            add("bad_version", base[:4] + struct.pack("<H", int(rng.integers(2, 65536))) + base[6:])
        elif choice == 4:
            add("wrong_kind", base[:6] + bytes([int(rng.choice([0, 2, 3, 9]))]) + base[7:])
        elif choice == 5:
            add("too_large", base + rng.bytes(80_000))  # beyond what the model's frames take
        elif choice == 6:
            add("too_large", PREFIX.pack(b"DPSW", 1, 1, 0, len(header), payload_length + 1) + header + payload + b"\0")
        elif choice == 7:
            garbage = rng.bytes(int(rng.integers(1, 200))).replace(b"{", b"(")
            add("bad_header", PREFIX.pack(b"DPSW", 1, 1, 0, len(garbage), 0) + garbage)
        elif choice == 8:
            text = header.replace(b'"request":', b'"request_":')
            add("bad_header", PREFIX.pack(b"DPSW", 1, 1, 0, len(text), payload_length) + text + payload)
        elif choice == 9:
            text = header.replace(b'"state":[', b'"state":[1e39,', 1).replace(b'"state":[1e39,0.', b'"state":[1e39,', 1)
            add("not_finite" if text.count(b",") == header.count(b",") else "bad_header",
                PREFIX.pack(b"DPSW", 1, 1, 0, len(text), payload_length) + text + payload)
        elif choice == 10:
            text = header.replace(b'"seq":', b'"seq":-', 1)
            add("out_of_range", PREFIX.pack(b"DPSW", 1, 1, 0, len(text), payload_length) + text + payload)
        elif choice == 11:
            text = header.replace(b'"rgb8"', b'"yuv2"', 1)
            add("bad_image", PREFIX.pack(b"DPSW", 1, 1, 0, len(text), payload_length) + text + payload)
        else:
            add("bad_robot_id", encode_observation(robot.observation(5000 + i, True, robot="intruder")))
    return messages, expected


def test_thousands_of_bad_messages_are_refused_and_counted_and_a_good_one_still_gets_its_chunk(gateway):
    robot = Robot(gateway.port, session=1001)
    try:
        before = robot.status()["rejected"]
        robot.send(encode_observation(robot.observation(100, request=False)))
        time.sleep(0.3)
        # Refusals that depend on the gateway's clock and state go first, while they are fresh.
        expected = {"stale": 0, "out_of_order": 0, "missing_input": 0, "shape_mismatch": 0}
        for i in range(50):
            robot.send(encode_observation(robot.observation(200 + i, True, stamp_ns=time.time_ns() - 10 * WATCHDOG_MS * 10**6)))
            robot.send(encode_observation(robot.observation(300 + i, True, stamp_ns=time.time_ns() + 10 * WATCHDOG_MS * 10**6)))
            robot.send(encode_observation(robot.observation(50, True)))  # below 100, taken already
            missing = robot.observation(400 + i, True)
            del missing.images["left_wrist"]
            robot.send(encode_observation(missing))
            small = {c: np.zeros((IMAGE[0] - 4, IMAGE[1], 3), np.uint8) for c in CAMERAS}
            robot.send(encode_observation(robot.observation(500 + i, True, images=small)))
            expected["stale"] += 2
            expected["out_of_order"] += 1
            expected["missing_input"] += 1
            expected["shape_mismatch"] += 1
        messages, decoded = _fuzz(robot, np.random.default_rng(0), encode_observation(robot.observation(1, True)))
        for reason, count in decoded.items():
            expected[reason] = expected.get(reason, 0) + count
        for message in messages:
            robot.send(message)
        total = sum(expected.values())
        assert total >= 10_000
        deadline = time.monotonic() + 120
        while True:
            rejected = robot.status()["rejected"]
            if sum(rejected.values()) - sum(before.values()) >= total or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        assert {r: rejected[r] - before[r] for r in rejected if rejected[r] != before[r]} == expected
        robot.send(encode_observation(robot.observation(101, request=True)))
        chunk = robot.chunk_for(101)
        assert chunk.actions.shape == (8, 17)
        assert robot.status()["last_seq"] == 101
    finally:
        robot.close()


def test_the_watchdog_commands_a_safe_stop_when_observations_stop(gateway):
    robot = Robot(gateway.port, session=2002)
    try:
        last = robot.observation(1, request=True)
        robot.send(encode_observation(last))
        chunk = robot.chunk_for(1)
        stop = robot.chunk_for(1, timeout_s=10 * WATCHDOG_MS / 1000, safe_stop=True)
        assert stop.reason == "watchdog" and stop.actions.shape == (1, 17)
        hold = stop.actions[0]
        assert hold[0] == 0 and hold[1] == 0  # base still
        assert hold[2] == last.state[5] and np.array_equal(hold[3:9], last.state[6:12])  # lift and arm held
        assert (hold[9], hold[16]) == (chunk.actions[-1, 9], chunk.actions[-1, 16])  # grippers as commanded
        watchdog = robot.status()["watchdog"]
        assert watchdog["state"] == "tripped" and watchdog["trips"] >= 1
        robot.send(encode_observation(robot.observation(2, request=False)))
        time.sleep(0.3)
        assert robot.status()["watchdog"]["state"] == "ok"
    finally:
        robot.close()


def test_the_watchdog_trips_once_per_silence_and_once_per_overdue_prediction():
    watchdog = Watchdog(timeout_ns=100, prediction_timeout_ns=50)
    assert watchdog.check(1_000, None) is None  # no observation yet: nothing to stop
    watchdog.observed(0)
    assert watchdog.check(100, None) is None
    assert watchdog.check(101, None) == SILENCE
    assert watchdog.check(500, None) is None  # once per trip
    watchdog.observed(600)
    assert watchdog.check(5_000, 4_990) is None  # silence does not count while a chunk is computed
    assert watchdog.check(5_041, 4_990) == OVERDUE  # the prediction's own clock does
    assert watchdog.check(9_000, 4_990) is None  # once per prediction
    assert watchdog.check(9_040, 9_000) is None and watchdog.check(9_051, 9_000) == OVERDUE  # the next one
    assert watchdog.to_json() | {"timeout_ms": None} == {
        "state": "tripped", "timeout_ms": None, "trips": 3, "last_trip": OVERDUE,
        "prediction_timeout_ms": 5e-05, "overdue_predictions": 2,
    }


def test_a_prediction_past_its_deadline_gets_a_safe_stop_and_its_chunk_is_never_sent(tmp_path):
    """A real model slower than the deadline (100 DDIM steps against 1 ms): the robot is told to
    stop while the prediction runs, and the chunk it finally makes is dropped."""
    model = save_tiny_model(tmp_path / "slow", "diffusion", num_inference_steps=100)
    process = GatewayProcess(model, "gw-slow", tmp_path, ["--prediction-timeout-ms", "1", "--watchdog-ms", "10000"])
    try:
        process.wait_ready()
        robot = Robot(process.port, session=4004, robot="gw-slow")
        try:
            for seq in (1, 2):  # and the gateway goes on with the next request
                robot.send(encode_observation(robot.observation(seq, request=True)))
                stop = robot.chunk_for(seq, safe_stop=True)
                assert stop.reason == "prediction_overdue" and stop.actions.shape == (1, 17)
                status = robot.status_until(lambda s, seq=seq: s["late_chunks_dropped"] == seq)
            assert status["chunks_sent"] == 0 and status["safe_stops_sent"] == 2
            assert status["watchdog"]["overdue_predictions"] == 2 and status["watchdog"]["last_trip"] == "prediction_overdue"
            time.sleep(0.5)
            while not robot.chunks.empty():
                assert robot.chunks.get().safe_stop  # no late chunk ever reached the robot
        finally:
            robot.close()
    finally:
        process.kill()
    assert "a prediction passed 1 ms: safe stop" in process.log.read_text()


def test_a_second_gateway_for_a_served_robot_a_port_in_use_and_a_missing_alias_are_refused(gateway, tmp_path):
    model = tmp_path / "unused"  # refused before any model is read
    model.mkdir()
    commands = {
        "second": ["--model", str(model), "--robot", ROBOT, "--connect", endpoint(gateway.port)],
        "busy": ["--model", str(model), "--robot", "other", "--listen", endpoint(gateway.port)],
        "missing": ["--model", "nothing@production", "--robot", "other", "--listen", "tcp/127.0.0.1:0",
                    "--tracking-uri", f"sqlite:///{tmp_path / 'mlflow.db'}"],
        "device": ["--model", str(model), "--robot", "other", "--listen", "tcp/127.0.0.1:0", "--device", "tpu"],
    }
    errors = {}
    for name, args in commands.items():  # one at a time: on two cores, parallel start-ups are slower
        process = subprocess.run(doorpass_command(["gateway", "serve", *args, "--json"]), env=quiet_env(), cwd=tmp_path,
                                 capture_output=True, text=True, timeout=120)
        stderr = process.stderr
        assert process.returncode == 2, stderr[-2000:]
        errors[name] = [line for line in stderr.splitlines() if line.startswith("error:")]
        assert len(errors[name]) == 1 and stderr.strip().splitlines()[-1] == errors[name][0]  # MLflow logs its own set-up
    assert errors["second"] == [
        f"error: robot '{ROBOT}' is already served by another gateway (liveliness token doorpass/{ROBOT}/alive/gateway is held)"
    ]
    assert "Address already in use" in errors["busy"][0]
    assert "no version of 'nothing' has alias 'production'" in errors["missing"][0]
    assert errors["device"] == ["error: --device 'tpu': not a device (cpu, cuda, cuda:N)"]


def test_the_gateway_follows_its_alias_and_keeps_serving_when_a_version_fails_to_load(tmp_path):
    from mlflow import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    registry = MlflowClient(tracking_uri=uri, registry_uri=uri)
    experiment = registry.create_experiment("gateway", artifact_location=(tmp_path / "artifacts").as_uri())
    run_id = registry.create_run(experiment).info.run_id
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "policy.json").write_text("{}")
    for name, folder in (("a", save_tiny_model(tmp_path / "a", "state", 0)), ("b", save_tiny_model(tmp_path / "b", "state", 1)), ("c", broken)):
        registry.log_artifacts(run_id, str(folder), name)
    registry.create_registered_model("door")

    def promote(artifact: str) -> str:
        version = registry.create_model_version("door", f"runs:/{run_id}/{artifact}", run_id).version
        registry.set_registered_model_alias("door", "production", version)
        return str(version)

    first = promote("a")
    gateway = GatewayProcess("door@production", "alias-test", tmp_path, ["--poll-alias-s", "0.5", "--tracking-uri", uri])
    robot = None
    try:
        gateway.wait_ready()
        robot = Robot(gateway.port, session=3003, robot="alias-test", cameras=())
        seq = iter(range(1, 1000))

        def served_by() -> str:
            return robot.version_serving(next(seq))

        assert robot.status()["model"]["version"] == first and served_by() == first
        second = promote("b")
        robot.status_until(lambda s: s["model"]["version"] == second)
        assert served_by() == second
        third = promote("c")
        status = robot.status_until(lambda s: (s["model_update"] or {}).get("state") == "failed")
        assert status["model_update"]["version"] == third and "does not load" in status["model_update"]["error"]
        assert status["model"]["version"] == second and served_by() == second
    finally:
        if robot is not None:
            robot.close()
        summary = gateway.stop()
    assert summary["model_version"] == second and summary["chunks_sent"] == 3


ZENOH_MESSAGES = [
    "put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
    "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
]


def test_over_tls_with_access_control_only_the_robots_certificate_is_heard(tmp_path):
    """Mutual TLS with certificates the test makes; the gateway's access control lets only the
    robot's certificate (common name ``robot-tls``) use the robot's keys, so a peer holding another
    certificate of the same CA publishes observations that never reach the gateway."""
    certs, robot_id = tmp_path / "certs", "tls-r1"
    make_certificates(certs, ["gateway", "robot-tls", "intruder"])
    access_control = {
        "enabled": True,
        "default_permission": "deny",
        "rules": [{"id": "robot keys", "permission": "allow", "flows": ["ingress", "egress"],
                   "messages": ZENOH_MESSAGES, "key_exprs": [f"doorpass/{robot_id}/**"]}],
        "subjects": [{"id": "the robot", "cert_common_names": ["robot-tls"]}],
        "policies": [{"rules": ["robot keys"], "subjects": ["the robot"]}],
    }
    (tmp_path / "gateway.json5").write_text(json.dumps(tls_config(certs, "gateway", access_control)))
    (tmp_path / "robot.json5").write_text(json.dumps(tls_config(certs, "robot-tls")))
    model = save_tiny_model(tmp_path / "model", "state")
    gateway = GatewayProcess(model, robot_id, tmp_path, ["--config", str(tmp_path / "gateway.json5")], listen="tls/localhost:{port}")
    robot = intruder = None
    try:
        robot = zenoh_session(gateway.port, tls_config(certs, "robot-tls"), "tls", "localhost")
        gateway.wait_ready(session=robot)
        sim = subprocess.run(
            doorpass_command(["robot", "sim", "--connect", f"tls/localhost:{gateway.port}", "--config", str(tmp_path / "robot.json5"),
                              "--robot", robot_id, "--episodes", "1", "--set", "episode.time_limit=1", "--json"]),
            env=quiet_env(), capture_output=True, text=True, timeout=300,
        )
        assert sim.returncode == 0, sim.stderr[-2000:]
        assert json.loads(sim.stdout.strip().splitlines()[-1])["latency_ms"]["count"] >= 1

        def status() -> dict:
            return decode_status(list(robot.get(f"doorpass/{robot_id}/status", timeout=5.0))[0].ok.payload.to_bytes())

        before = status()
        intruder = zenoh_session(gateway.port, tls_config(certs, "intruder"), "tls", "localhost")
        chunks: queue.Queue = queue.Queue()
        intruder.declare_subscriber(f"doorpass/{robot_id}/actions", lambda sample: chunks.put(sample))
        time.sleep(0.5)
        for seq in range(20):
            forged = Observation(robot_id, 77, seq, time.time_ns(), EpisodeMark(0, 1, seq), True,
                                 np.zeros(20, np.float32), np.zeros(len(PRIVILEGED_NAMES), np.float32))
            intruder.put(f"doorpass/{robot_id}/observation", encode_observation(forged))
        assert list(intruder.get(f"doorpass/{robot_id}/status", timeout=2.0)) == []
        after = status()
        assert (after["observations"], after["rejected_total"]) == (before["observations"], before["rejected_total"])
        assert chunks.empty()
    finally:
        for session in (robot, intruder):
            if session is not None:
                session.close()
        gateway.kill()


def test_gateway_status_prints_what_the_status_query_answers_and_names_a_robot_nobody_serves(gateway):
    robot = Robot(gateway.port, session=9090)
    try:
        robot.send(encode_observation(robot.observation(0, False, state=np.full(20, 9.0, np.float32))))  # out of range
        refused = robot.status_until(lambda s: s["rejected"]["out_of_range"] >= 1)["rejected"]["out_of_range"]
    finally:
        robot.close()
    base = ["gateway", "status", "--connect", endpoint(gateway.port)]
    asked = subprocess.run(doorpass_command([*base, "--robot", ROBOT, "--json"]), env=quiet_env(),
                           capture_output=True, text=True, timeout=120)
    assert asked.returncode == 0, asked.stderr[-2000:]
    status = json.loads(asked.stdout.strip().splitlines()[-1])
    assert status["robot"] == ROBOT and status["model"]["cameras"] == list(CAMERAS)
    assert status["rejected"]["out_of_range"] >= refused
    readable = subprocess.run(doorpass_command([*base, "--robot", ROBOT]), env=quiet_env(),
                              capture_output=True, text=True, timeout=120)
    assert readable.returncode == 0 and f"robot: {ROBOT}" in readable.stdout.splitlines()
    nobody = subprocess.run(doorpass_command([*base, "--robot", "nobody", "--wait-s", "1"]), env=quiet_env(),
                            capture_output=True, text=True, timeout=120)
    assert nobody.returncode == 2
    assert nobody.stderr.strip().splitlines() == [
        f"error: no gateway of robot 'nobody' answered a status query (connect {endpoint(gateway.port)}) within 1 s"
    ]
