"""Sub-commands of the serving side: ``gateway serve``, ``gateway status``, ``robot sim``."""

from __future__ import annotations

import argparse
from pathlib import Path

from doorpass.commandline import (
    add_common,
    add_overrides,
    add_tracking,
    lazy_handler,
    non_negative_float,
    non_negative_int,
    positive_int,
)
from doorpass.seeding import EVALUATION_SEED_DEFAULT


def register(subparsers: argparse._SubParsersAction) -> None:
    gateway = subparsers.add_parser("gateway", help="the robot gateway")
    actions = gateway.add_subparsers(dest="gateway_command", metavar="ACTION", parser_class=type(gateway))
    serve = actions.add_parser("serve", help="serve the aliased model to robots over zenoh")
    serve.add_argument(
        "--model", required=True, metavar="NAME@ALIAS|FOLDER",
        help="a registered model and alias (followed when it moves), or a checkpoint or deployment folder",
    )
    serve.add_argument("--robot", required=True, metavar="ID", help="the robot served (keys doorpass/ID/...)")
    endpoint = serve.add_mutually_exclusive_group()
    endpoint.add_argument(
        "--listen", action="append", metavar="ENDPOINT",
        help="zenoh endpoint to listen on (default: tcp/127.0.0.1:7447 unless --config says)",
    )
    endpoint.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint to connect to")
    serve.add_argument("--config", type=Path, metavar="ZENOH_JSON5", help="zenoh config file (TLS, access control, ...)")
    serve.add_argument(
        "--device", default="cpu", metavar="DEVICE",
        help="torch device the model runs on: cpu, cuda or cuda:N; bf16 and fp16 deployments and "
        "checkpoints use it, fp32 and int8 (ONNX) deployments run on the CPU (default: cpu)",
    )
    serve.add_argument(
        "--watchdog-ms", type=positive_int, default=500, metavar="N",
        help="silence after which a safe stop goes out; also how old an observation may be (default: 500)",
    )
    serve.add_argument(
        "--prediction-timeout-ms", type=positive_int, default=2000, metavar="N",
        help="a prediction running longer than this gets a safe stop, and its chunk is dropped (default: 2000)",
    )
    serve.add_argument(
        "--poll-alias-s", type=positive_float, default=10.0, metavar="S",
        help="seconds between looks at the alias (default: 10)",
    )
    add_tracking(serve)
    add_common(serve)
    serve.set_defaults(handler=lazy_handler("doorpass.services.robot_gateway.serve:run"))

    status = actions.add_parser("status", help="ask the gateway serving a robot for its status")
    status.add_argument("--connect", required=True, action="append", metavar="ENDPOINT", help="zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    status.add_argument("--robot", required=True, metavar="ID", help="the robot whose gateway is asked")
    status.add_argument("--config", type=Path, metavar="ZENOH_JSON5", help="zenoh config file (TLS, access control, ...)")
    status.add_argument(
        "--wait-s", type=positive_float, default=5.0, metavar="S", help="how long to wait for the answer (default: 5)"
    )
    add_common(status)
    status.set_defaults(handler=lazy_handler("doorpass.services.robot_gateway.query:run"))

    robot = subparsers.add_parser("robot", help="robots that speak the wire protocol")
    robot_actions = robot.add_subparsers(dest="robot_command", metavar="ACTION", parser_class=type(robot))
    sim = robot_actions.add_parser("sim", help="a simulated robot that speaks the wire protocol")
    sim.add_argument("--connect", required=True, action="append", metavar="ENDPOINT", help="zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    sim.add_argument("--robot", required=True, metavar="ID", help="this robot's id (keys doorpass/ID/...)")
    sim.add_argument("--episodes", type=positive_int, default=1, help="episodes to run (default: 1)")
    sim.add_argument(
        "--seed", type=non_negative_int, default=EVALUATION_SEED_DEFAULT,
        help=f"evaluation seed: episode i is scene_seed(seed, i), as in doorpass eval (default: {EVALUATION_SEED_DEFAULT})",
    )
    sim.add_argument("--scenario", default="nominal", help="nominal | disturbance | unseen_colors (default: nominal)")
    sim.add_argument("--preset", default="paper", help="sim preset under configs/sim (default: paper)")
    sim.add_argument(
        "--realtime", action="store_true",
        help="advance at the control rate on the wall clock instead of waiting for each chunk",
    )
    sim.add_argument("--config", type=Path, metavar="ZENOH_JSON5", help="zenoh config file (TLS, access control, ...)")
    sim.add_argument(
        "--wait-s", type=positive_float, default=30.0, metavar="S",
        help="how long to wait for the gateway, and for a chunk in stepped mode (default: 30)",
    )
    add_overrides(sim)
    add_common(sim)
    sim.set_defaults(handler=lazy_handler("doorpass.robot_sim.command:run"))


def positive_float(text: str) -> float:
    """A finite number > 0 (seconds)."""
    value = non_negative_float(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text}")
    return value
