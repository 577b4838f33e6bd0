"""Sub-commands of the serving side: ``promote``, ``gateway serve``, ``robot sim``."""

from __future__ import annotations

import argparse

from doorpass.commandline import add_common, add_tracking, not_built


def register(subparsers: argparse._SubParsersAction) -> None:
    promote = subparsers.add_parser(
        "promote", help="register, quantize, gate on success, set the alias the gateway serves"
    )
    promote.add_argument("--run", required=True, metavar="RUN_ID", help="MLflow run id")
    add_tracking(promote)
    add_common(promote)
    promote.set_defaults(handler=not_built("promote"))

    gateway = subparsers.add_parser("gateway", help="the robot gateway")
    actions = gateway.add_subparsers(dest="gateway_command", metavar="ACTION", parser_class=type(gateway))
    serve = actions.add_parser("serve", help="serve the aliased model to robots over zenoh")
    add_tracking(serve)
    add_common(serve)
    serve.set_defaults(handler=not_built("gateway serve"))

    robot = subparsers.add_parser("robot", help="robots that speak the wire protocol")
    robot_actions = robot.add_subparsers(dest="robot_command", metavar="ACTION", parser_class=type(robot))
    sim = robot_actions.add_parser("sim", help="a simulated robot that speaks the wire protocol")
    sim.add_argument("--connect", required=True, metavar="ENDPOINT", help="zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    add_common(sim)
    sim.set_defaults(handler=not_built("robot sim"))
