"""``doorpass demo``: the loop, small, on embedded defaults, as a user would run it by hand.

Each stage is the real sub-command run as its own process (``doorpass collect ... --json`` and so
on), so the demo exercises exactly the contracts a user relies on: local Ray, a local zarr store,
MLflow on a sqlite file under the work directory. Stages whose services are not built yet are listed
in the summary as such, never simulated.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from doorpass.commandline import add_common, non_negative_int, positive_int
from doorpass.errors import DoorpassError

STAGES_NOT_BUILT: tuple[str, ...] = ("promote", "gateway serve", "robot sim")
"""Stages of the whole loop (DESIGN.md) whose services do not exist yet."""


class DemoStageFailed(DoorpassError):
    """A stage of the demo exited non-zero; its own message says why."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="the loop, small, on embedded defaults: collect, inspect, train, evaluate (what is built so far)",
        description=(
            "Run the loop on embedded defaults: expert rollouts on a local Ray into a local zarr store, "
            "the store's summary, a short cpu-small training run tracked in MLflow on sqlite, and its "
            "checkpoint driving the simulated robot (success rate logged to the run). "
            f"Not built yet, and listed as such: {', '.join(STAGES_NOT_BUILT)}."
        ),
    )
    parser.add_argument("--workdir", default="work/demo", help="where the demo writes (default: work/demo)")
    parser.add_argument("--episodes", type=positive_int, default=4, help="expert episodes (default: 4)")
    parser.add_argument("--workers", type=positive_int, default=2, help="rollout workers (default: 2)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="collection seed (default: 0)")
    parser.add_argument("--train-steps", type=positive_int, default=200, help="training steps (default: 200)")
    parser.add_argument("--config", default="cpu-small", help="train preset (default: cpu-small)")
    parser.add_argument(
        "--eval-episodes", type=positive_int, default=2, help="closed-loop evaluation episodes (default: 2)"
    )
    add_common(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> dict[str, Any]:
    started = time.perf_counter()
    workdir = Path(args.workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    store = workdir / "demos.zarr"
    tracking_uri = f"sqlite:///{workdir / 'mlflow.db'}"
    collected = _stage(
        "collect", "--store", str(store), "--episodes", str(args.episodes),
        "--workers", str(args.workers), "--seed", str(args.seed),
    )
    dataset = _stage("dataset", "info", "--store", str(store))
    trained = _stage(
        "train", "--store", str(store), "--config", args.config, "--steps", str(args.train_steps),
        "--checkpoint-every", str(args.train_steps), "--tracking-uri", tracking_uri,
    )
    evaluated = _stage(
        "eval", "--run", trained["run_id"], "--episodes", str(args.eval_episodes), "--workers", str(args.workers),
        "--tracking-uri", tracking_uri,
    )
    print(
        f"demo: the policy passed the door in {evaluated['successes']} of {evaluated['episodes']} simulated "
        f"episodes; browse the run with: mlflow ui --backend-store-uri {tracking_uri}",
        file=sys.stderr,
    )
    return {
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
        "stages_not_built": list(STAGES_NOT_BUILT),
        "seconds": round(time.perf_counter() - started, 1),
    }


def _stage(*command: str) -> dict[str, Any]:
    """Run ``doorpass COMMAND... --json``; its progress goes to the terminal, its summary is returned."""
    argv = [sys.executable, "-m", "doorpass.cli", *command, "--json"]
    print(f"demo: doorpass {' '.join(command)}", file=sys.stderr, flush=True)
    result = subprocess.run(argv, stdout=subprocess.PIPE, text=True)
    lines = result.stdout.strip().splitlines()
    if result.returncode != 0 or not lines:
        raise DemoStageFailed(f"demo stage 'doorpass {command[0]}' failed (exit {result.returncode})")
    for line in lines:
        print(f"  {line}", file=sys.stderr)
    return json.loads(lines[-1])
