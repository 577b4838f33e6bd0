"""The ``doorpass`` command: one entry point, a sub-command per job (see ``doorpass --help``).

Sub-commands are registered by provider modules, each a thin ``commands`` module that adds its
parsers and imports its heavy dependencies only when its handler runs, so ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from doorpass import __version__
from doorpass.commandline import OneLineParser, print_summary
from doorpass.errors import DoorpassError, RefusedError

PROVIDERS: tuple[str, ...] = (
    "doorpass.demo",
    "doorpass.study",
    "doorpass.expert.commands",
    "doorpass.services.collector.commands",
    "doorpass.services.trainer.commands",
    "doorpass.services.evaluator.commands",
    "doorpass.services.robot_gateway.commands",
    "doorpass.jobs",
)

DESCRIPTION = """\
Learn robot policies that open a heavy self-closing pull door and drive through it.

typical flow:
  doorpass expert --episodes 5 --seed 0                 watch the expert work (success, stages)
  doorpass collect --store work/demos.zarr --episodes 100 --workers 2
  doorpass dataset info --store work/demos.zarr
  doorpass train --store work/demos.zarr --config cpu-small
  doorpass eval --run RUN_ID --checkpoint all --episodes 20 --workers 2
every sub-command takes --json (a one-line JSON summary, printed last) and --help.
"""


def build_parser() -> OneLineParser:
    """The full parser, with every provider's sub-commands registered."""
    parser = OneLineParser(
        prog="doorpass",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"doorpass {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    for name in PROVIDERS:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one sub-command; returns the process exit code (0 ok, 2 bad input or failure)."""
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "handler", None):
            parser.print_help()
            return 2
        summary = args.handler(args)
    except RefusedError as error:
        print_summary(error.summary, getattr(args, "json", False))
        print(f"error: {error}", file=sys.stderr)
        return 2
    except DoorpassError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    print_summary(summary, getattr(args, "json", False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
