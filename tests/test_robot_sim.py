"""``doorpass robot sim`` against a real gateway: its stepped episodes are the evaluator's, exactly."""

from __future__ import annotations

import contextlib
import json
import subprocess
import time

import pytest

from doorpass.layout import STATE_NAMES
from doorpass.robot_sim.link import RobotLink, RobotLinkError
from doorpass.robot_sim.robot import SimRobot
from doorpass.runtime import PolicyAdapter, load_predictor
from doorpass.services.evaluator.episodes import run_policy_episode
from doorpass.sim import load_sim_config
from doorpass.sim.env import DoorPassEnv
from doorpass.wire import SessionConfig
from wire_support import GatewayProcess, doorpass_command, endpoint, quiet_env, save_tiny_model

ROBOT = "sim-test"
SEED = 1_000_000
EPISODES = 2
SIM = ["episode.time_limit=3", "images.height=24", "images.width=32"]
"""Short episodes, and frames of the tiny visual model's size."""
CONTROL_HZ = load_sim_config("paper", SIM).control.control_hz


@pytest.fixture(scope="module", params=["state", "diffusion"])
def served(request, tmp_path_factory):
    """A gateway on a tiny model: ``state`` (no cameras) or ``diffusion`` (three 24x32 cameras)."""
    folder = tmp_path_factory.mktemp("robot_sim")
    model = save_tiny_model(folder / "model", request.param, seed=2)  # a seed whose episodes outlast one chunk
    gateway = GatewayProcess(model, ROBOT, folder)
    try:
        gateway.wait_ready()
        yield model, gateway
    finally:
        gateway.kill()


def _robot_sim(gateway: GatewayProcess, *extra: str, robot: str = ROBOT) -> dict:
    args = ["robot", "sim", "--connect", endpoint(gateway.port), "--robot", robot, "--episodes", str(EPISODES),
            "--seed", str(SEED), *[a for o in SIM for a in ("--set", o)], *extra, "--json"]
    done = subprocess.run(doorpass_command(args), env=quiet_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def _in_process_episodes(predictor) -> list[dict]:
    """The evaluator's episodes of ``predictor`` on the robot sim's seeds, as JSON."""
    env = DoorPassEnv("paper", "nominal", tuple(SIM), cameras=tuple(predictor.config.cameras))
    adapter = PolicyAdapter(predictor, env.action_space.low, env.action_space.high)
    try:
        return [run_policy_episode(env, adapter, SEED, index).to_json() for index in range(EPISODES)]
    finally:
        env.close()


def test_stepped_episodes_over_zenoh_are_the_evaluators_in_process_episodes(served):
    model, gateway = served
    summary = _robot_sim(gateway)
    expected = _in_process_episodes(load_predictor(model))
    for outcome, reference in zip(summary["outcomes"], expected, strict=True):
        keys = [k for k in reference if k != "chunk_seconds"]
        assert {k: outcome[k] for k in keys} == {k: reference[k] for k in keys}
        assert outcome["chunks"] == len(reference["chunk_seconds"])
    assert sum(o["chunks"] for o in summary["outcomes"]) > EPISODES, "some episode must run on more than one chunk"
    assert summary["episodes"] == EPISODES and summary["mode"] == "stepped"
    assert summary["successes"] == sum(r["success"] for r in expected)
    assert summary["success_rate"] == summary["successes"] / EPISODES
    latency = summary["latency_ms"]
    assert latency["count"] == sum(o["chunks"] for o in summary["outcomes"]) and latency["p50"] <= latency["p99"]
    assert summary["model"]["name"] == "model"


def test_act_with_temporal_ensembling_is_served_an_action_a_step_as_the_evaluator_averages_them(tmp_path):
    """The gateway keeps the ensemble: every step's request gets the average of every chunk that
    covers that step, so the stepped episodes over zenoh are the in-process ones exactly."""
    model = save_tiny_model(tmp_path / "model", "act-state", seed=2)
    predictor = load_predictor(model)
    assert predictor.config.temporal_ensemble_coeff is not None
    robot = "sim-test-act"  # beside the module's gateway for ROBOT
    gateway = GatewayProcess(model, robot, tmp_path)
    try:
        gateway.wait_ready()
        summary = _robot_sim(gateway, robot=robot)
        realtime = _robot_sim(gateway, "--realtime", robot=robot)
        link = RobotLink(robot, SessionConfig(connect=(endpoint(gateway.port),)))
        link.open(wait_s=30)
        served_coeff = link.status()["model"]["temporal_ensemble_coeff"]
        link.close()
    finally:
        gateway.kill()
    assert served_coeff == predictor.config.temporal_ensemble_coeff
    expected = _in_process_episodes(predictor)
    for outcome, reference in zip(summary["outcomes"], expected, strict=True):
        keys = [k for k in reference if k != "chunk_seconds"]
        assert {k: outcome[k] for k in keys} == {k: reference[k] for k in keys}
        steps = round(reference["seconds"] * CONTROL_HZ)
        assert outcome["chunks"] == len(reference["chunk_seconds"]) == steps  # one chunk a step
    for outcome in realtime["outcomes"]:  # on the wall clock: asked every step, held only at the start
        steps = round(outcome["seconds"] * CONTROL_HZ)
        assert outcome["held_steps"] <= 2 and outcome["chunks"] >= steps - 2, outcome


def test_realtime_episodes_run_on_the_wall_clock_and_report_their_latency(served):
    _, gateway = served
    summary = _robot_sim(gateway, "--realtime")
    assert summary["mode"] == "realtime" and summary["episodes"] == EPISODES
    for outcome in summary["outcomes"]:
        assert outcome["chunks"] >= 1
    assert summary["latency_ms"]["count"] >= EPISODES


def test_a_robot_with_no_gateway_says_so(tmp_path):
    args = ["robot", "sim", "--connect", "tcp/127.0.0.1:9", "--robot", "nobody", "--wait-s", "1"]
    done = subprocess.run(doorpass_command(args), env=quiet_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "error: no gateway serves robot 'nobody' (connect tcp/127.0.0.1:9) after 1 s"
    ]


class _LateFirstRequest:
    """A robot link whose first request reaches the wire 0.7 s after it was stamped: a pause of the
    robot's process longer than the gateway's 500 ms window, so the gateway refuses it as stale."""

    def __init__(self, link) -> None:
        self.link = link
        self.delayed = 0

    def publish(self, observation) -> None:
        if observation.request and not self.delayed:
            self.delayed += 1
            time.sleep(0.7)
        self.link.publish(observation)

    def __getattr__(self, name):
        return getattr(self.link, name)


@contextlib.contextmanager
def _robot_parts(served):
    """An open link to the served gateway, the served model's predictor and an environment that
    renders what it reads; closed afterwards."""
    model, gateway = served
    link = RobotLink(ROBOT, SessionConfig(connect=(endpoint(gateway.port),)))
    link.open(wait_s=30)
    predictor = load_predictor(model)
    env = DoorPassEnv("paper", "nominal", tuple(SIM), cameras=tuple(predictor.config.cameras))
    try:
        yield link, predictor, env
    finally:
        env.close()
        link.close()


def test_a_request_the_gateway_refused_as_stale_is_sent_again_and_the_episode_is_unchanged(served):
    with _robot_parts(served) as (link, predictor, env):
        late = _LateFirstRequest(link)
        outcome = SimRobot(late, env, wait_s=30).run_episode(SEED, 0, realtime=False).to_json()
        stale_refusals = link.status()["rejected"]["stale"]
        adapter = PolicyAdapter(predictor, env.action_space.low, env.action_space.high)
        reference = run_policy_episode(env, adapter, SEED, 0).to_json()
    assert late.delayed == 1 and stale_refusals >= 1
    keys = [k for k in reference if k != "chunk_seconds"]
    assert {k: outcome[k] for k in keys} == {k: reference[k] for k in keys}


class _OdometryFault:
    """The environment with a faulty odometry: every observation's ``odom_yaw`` reads 5 rad,
    beyond the codec's sane +-4 rad."""

    def __init__(self, env) -> None:
        self.env = env

    def _faulty(self, observation):
        state = observation["state"].copy()
        state[STATE_NAMES.index("odom_yaw")] = 5.0
        return {**observation, "state": state}

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        return self._faulty(observation), info

    def step(self, action):
        observation, *rest = self.env.step(action)
        return (self._faulty(observation), *rest)

    def __getattr__(self, name):
        return getattr(self.env, name)


def test_a_request_the_codec_refuses_ends_the_run_naming_the_value_not_after_the_wait(served):
    with _robot_parts(served) as (link, _, env):
        robot = SimRobot(link, _OdometryFault(env), wait_s=120)
        with pytest.raises(RobotLinkError) as refused:
            robot.run_episode(SEED, 0, realtime=False)
        out_of_range = link.status()["rejected"]["out_of_range"]
    assert "(out_of_range)" in str(refused.value) and "odom_yaw" in str(refused.value)
    assert "sending it again cannot help" in str(refused.value)
    assert out_of_range >= 1
