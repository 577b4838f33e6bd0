"""Sub-commands of the evaluation service: ``eval``, ``evaluator serve``."""

from __future__ import annotations

import argparse

from doorpass.commandline import add_common, add_tracking, non_negative_int, not_built, positive_int


def register(subparsers: argparse._SubParsersAction) -> None:
    evaluate = subparsers.add_parser("eval", help="score a run's checkpoint in simulation")
    evaluate.add_argument("--run", required=True, metavar="RUN_ID", help="MLflow run id")
    evaluate.add_argument("--episodes", type=positive_int, default=10, help="rollouts (default: 10)")
    evaluate.add_argument("--seed", type=non_negative_int, default=1_000_000, help="first evaluation seed")
    add_tracking(evaluate)
    add_common(evaluate)
    evaluate.set_defaults(handler=not_built("eval"))

    evaluator = subparsers.add_parser("evaluator", help="the evaluation service")
    actions = evaluator.add_subparsers(dest="evaluator_command", metavar="ACTION", parser_class=type(evaluator))
    serve = actions.add_parser("serve", help="score every new checkpoint as it appears")
    add_tracking(serve)
    add_common(serve)
    serve.set_defaults(handler=not_built("evaluator serve"))
