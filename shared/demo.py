"""``doorpass demo``: the loop, small, on embedded defaults, as a user would run it by hand.

Each stage is the real sub-command run as its own process (``doorpass collect ... --json`` and so
on), so the demo exercises exactly the contracts a user relies on: local Ray, a local zarr store,
MLflow on a sqlite file under the work directory, the gateway and the simulated robot on zenoh over
loopback. Success rates are the stages' own figures, whatever they are. The demo names each stage
as it starts; the stage shows its own progress (:mod:`doorpass.progress`) on the demo's stderr.
"""

from __future__ import annotations

import argparse
import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from doorpass.commandline import add_common, non_negative_float, non_negative_int, positive_int
from doorpass.errors import DoorpassError
from doorpass.tracking import ui_page

DEMO_MODEL_NAME = "doorpass-demo"
"""Registered model the demo promotes and serves."""
MLFLOW_UI_URL = "http://127.0.0.1:5000"
"""Where ``mlflow ui`` serves by default."""
CAMERALESS_FRAMES = (24, 32)
"""(height, width) of the frames the demo collects when its training preset reads no camera (the
``state`` preset): the store keeps small frames, so rollouts are not spent rendering."""
STAGES = ("collect", "dataset", "train", "eval", "promote", "gateway", "robot")
"""The demo's stages in order: the first word of each sub-command it runs."""


class DemoStageFailed(DoorpassError):
    """A stage of the demo exited non-zero; its own message says why."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="the whole loop, small, on embedded defaults: collect, train, evaluate, promote, serve, drive",
        description=(
            "Run the loop on embedded defaults: expert rollouts on a local Ray into a local zarr store, "
            "the store's summary, a short training run tracked in MLflow on sqlite, its checkpoint scored "
            "in simulation, promoted to the model registry (exported, scored again, aliased), served by the "
            "zenoh gateway on loopback, and the simulated robot driven through the door over zenoh."
        ),
    )
    parser.add_argument("--workdir", default="work/demo", help="where the demo writes (default: work/demo)")
    parser.add_argument(
        "--preset", default="demo",
        help="sim preset of every stage (default: demo, the paper's scenes from one start pose)",
    )
    parser.add_argument("--episodes", type=positive_int, default=48, help="expert episodes (default: 48)")
    parser.add_argument("--workers", type=positive_int, default=2, help="rollout workers (default: 2)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="collection seed (default: 0)")
    parser.add_argument(
        "--action-noise", type=non_negative_float, default=1.0,
        help="collect's --action-noise: perturbed rollouts that show the expert recovering (default: 1)",
    )
    parser.add_argument("--train-steps", type=positive_int, default=3000, help="training steps (default: 3000)")
    parser.add_argument("--config", default="state", help="train preset (default: state)")
    parser.add_argument(
        "--eval-episodes", type=positive_int, default=4,
        help="closed-loop episodes of each scoring stage: eval, promote, robot sim (default: 4)",
    )
    parser.add_argument(
        "--min-success", type=non_negative_float, default=0.0,
        help="promotion gate (default: 0, so the demo serves whatever it trained; use 0.5 or more for real)",
    )
    add_common(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> dict[str, Any]:
    from doorpass.sim.config import load_sim_config

    started = time.perf_counter()
    load_sim_config(args.preset)  # an unknown preset is refused before anything is written
    frame_size = _frame_size(args.config)
    workdir = Path(args.workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    store = workdir / "demos.zarr"
    tracking_uri = f"sqlite:///{workdir / 'mlflow.db'}"
    episodes = str(args.eval_episodes)
    preset = ["--preset", args.preset]
    collected = _stage(
        "collect", "--store", str(store), "--episodes", str(args.episodes), "--workers", str(args.workers),
        "--seed", str(args.seed), *preset, "--action-noise", str(args.action_noise), *frame_size,
    )
    dataset = _stage("dataset", "info", "--store", str(store))
    trained = _stage(
        "train", "--store", str(store), "--config", args.config, "--steps", str(args.train_steps),
        "--checkpoint-every", str(args.train_steps), "--tracking-uri", tracking_uri,
    )
    evaluated = _stage(
        "eval", "--run", trained["run_id"], "--episodes", episodes, "--workers", str(args.workers), *preset,
        "--tracking-uri", tracking_uri,
    )
    promoted = _stage(
        "promote", "--run", trained["run_id"], "--name", DEMO_MODEL_NAME, "--min-success", str(args.min_success),
        "--episodes", episodes, "--workers", str(args.workers), *preset, "--tracking-uri", tracking_uri,
    )
    robot = "demo-robot"
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    with _Gateway(
        "gateway", "serve", "--model", f"{DEMO_MODEL_NAME}@{promoted['alias']}", "--robot", robot,
        "--listen", endpoint, "--tracking-uri", tracking_uri,
    ) as gateway:
        driven = _stage("robot", "sim", "--connect", endpoint, "--robot", robot, "--episodes", episodes, *preset)
    served = gateway.summary
    print(
        f"demo: over zenoh the promoted model (version {promoted['version']}, {promoted['precision']}) passed "
        f"the door in {driven['successes']} of {driven['episodes']} simulated '{args.preset}' episodes "
        f"(in process: {evaluated['successes']} of {evaluated['episodes']}); browse the runs and the "
        f"registry with: mlflow ui --backend-store-uri {tracking_uri} (the training run: "
        f"{ui_page(MLFLOW_UI_URL, trained['experiment_id'], trained['run_id'])})",
        file=sys.stderr,
    )
    return {
        "preset": args.preset,
        "store": str(store),
        "episodes": collected.get("episodes"),
        "successes": collected.get("successes"),
        "success_rate": collected.get("success_rate"),
        "dataset_steps": dataset.get("steps"),
        "run_id": trained.get("run_id"),
        "tracking_uri": tracking_uri,
        "final_loss": trained.get("final_loss"),
        "eval_episodes": evaluated["episodes"],
        "eval_successes": evaluated["successes"],
        "eval_success_rate": evaluated["success_rate"],
        "model_uri": promoted["model_uri"],
        "promoted": promoted["promoted"],
        "promote_success_rate": promoted["success_rate"],
        "robot_episodes": driven["episodes"],
        "robot_successes": driven["successes"],
        "robot_success_rate": driven["success_rate"],
        "robot_latency_ms": driven.get("latency_ms"),
        "gateway_chunks_sent": served.get("chunks_sent"),
        "seconds": round(time.perf_counter() - started, 1),
    }


def _frame_size(train_preset: str) -> list[str]:
    """``collect``'s ``--set`` arguments for the frame size: :data:`CAMERALESS_FRAMES` when the
    training preset reads no camera, else none (the sim preset's own size)."""
    from doorpass.services.trainer.config import load_train_config, resolve_policy_config

    if resolve_policy_config(load_train_config(train_preset)).cameras:
        return []
    height, width = CAMERALESS_FRAMES
    return ["--set", f"images.height={height}", "--set", f"images.width={width}"]


def _stage(*command: str) -> dict[str, Any]:
    """Run ``doorpass COMMAND... --json``; its progress goes to the terminal, its summary is returned."""
    argv = [sys.executable, "-m", "doorpass.cli", *command, "--json"]
    _announce(command)
    result = subprocess.run(argv, stdout=subprocess.PIPE, text=True)
    lines = result.stdout.strip().splitlines()
    if result.returncode != 0 or not lines:
        raise DemoStageFailed(f"demo stage 'doorpass {command[0]}' failed (exit {result.returncode})")
    for line in lines:
        print(f"  {line}", file=sys.stderr)
    return json.loads(lines[-1])


def _announce(command: tuple[str, ...], how: str = "") -> None:
    """One line on stderr as a stage starts: ``demo [3/7]: doorpass train ...``."""
    number = STAGES.index(command[0]) + 1
    print(f"demo [{number}/{len(STAGES)}]: doorpass {' '.join(command)}{how}", file=sys.stderr, flush=True)


def _free_port() -> int:
    """A TCP port on 127.0.0.1 nobody listens on now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class _Gateway:
    """``doorpass gateway serve ... --json`` as a background process for the ``with`` block; stopped
    with SIGTERM at its end, its summary kept in :attr:`summary`."""

    def __init__(self, *command: str) -> None:
        self.command = command
        self.summary: dict[str, Any] = {}

    def __enter__(self) -> _Gateway:
        _announce(self.command, " (in the background)")
        argv = [sys.executable, "-m", "doorpass.cli", *self.command, "--json"]
        self.process = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
        return self

    def __exit__(self, *exc: object) -> None:
        self.process.send_signal(signal.SIGTERM)
        try:
            output, _ = self.process.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            self.process.kill()
            output, _ = self.process.communicate()
        lines = output.strip().splitlines()
        if self.process.returncode != 0 or not lines:
            if exc[0] is None:
                raise DemoStageFailed(f"demo stage 'doorpass {self.command[0]}' failed (exit {self.process.returncode})")
            return
        for line in lines:
            print(f"  {line}", file=sys.stderr)
        self.summary = json.loads(lines[-1])
