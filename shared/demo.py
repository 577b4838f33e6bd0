"""``doorpass demo``: the whole loop, small, on embedded defaults."""

from __future__ import annotations

import argparse

from doorpass.commandline import add_common, not_built


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="the whole loop, small: collect, train, evaluate, promote, serve, drive the sim robot",
        description="Run the whole loop on embedded defaults (local Ray, local store, MLflow on sqlite).",
    )
    parser.add_argument("--workdir", default="work/demo", help="where the demo writes (default: work/demo)")
    add_common(parser)
    parser.set_defaults(handler=not_built("demo"))
