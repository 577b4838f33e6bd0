"""Pieces every ``doorpass`` sub-command shares: argument types, the summary; progress is
:mod:`doorpass.progress`.

A sub-command is registered by a provider module's ``register(subparsers)``; its handler takes the
parsed arguments and returns its summary, a JSON-ready dict (shared keys: ``episodes``,
``successes``, ``success_rate``, ``store``, ``run_id``, ``model_uri``, ``seconds``).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from typing import Any, NoReturn

from doorpass.errors import DoorpassError

Handler = Callable[[argparse.Namespace], dict[str, Any]]


class ArgumentError(DoorpassError):
    """A command-line argument is missing or malformed."""


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line naming the problem (no usage dump)."""

    def error(self, message: str) -> NoReturn:
        raise ArgumentError(f"{self.prog}: {message}")


def positive_int(text: str) -> int:
    """An integer >= 1 (counts: episodes, workers, steps)."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def non_negative_int(text: str) -> int:
    """An integer >= 0 (seeds, offsets)."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0 (scales)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not value >= 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def add_common(parser: argparse.ArgumentParser) -> None:
    """Flags every sub-command takes."""
    parser.add_argument("--json", action="store_true", help="print a one-line JSON summary last")


def add_tracking(parser: argparse.ArgumentParser) -> None:
    """``--tracking-uri``: MLflow, defaulting to ``$MLFLOW_TRACKING_URI`` or the local sqlite file."""
    parser.add_argument(
        "--tracking-uri",
        default=None,
        help="MLflow tracking URI (default: $MLFLOW_TRACKING_URI, else sqlite under ./work)",
    )


def add_ray(parser: argparse.ArgumentParser) -> None:
    """``--ray-address``: a running cluster, defaulting to ``$RAY_ADDRESS`` or a new local Ray."""
    parser.add_argument(
        "--ray-address",
        default=None,
        help="Ray cluster address (default: $RAY_ADDRESS, else start a local Ray)",
    )


def add_overrides(parser: argparse.ArgumentParser) -> None:
    """``--set key.sub=value`` (repeatable): override any config value; values are YAML."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set randomization.lighting.enabled=false (repeatable)",
    )


def print_summary(summary: dict[str, Any], as_json: bool) -> None:
    """Print a summary: readable ``key: value`` lines, or one JSON object as the last line."""
    if as_json:
        print(json.dumps(summary, sort_keys=True, default=_json_default))
        return
    for key, value in summary.items():
        if isinstance(value, (dict, list)):
            value = json.dumps(value, default=_json_default)
        print(f"{key}: {value}")


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)


def not_built(command: str) -> Handler:
    """A handler for a sub-command whose capability does not exist yet: says so and fails."""

    def handler(args: argparse.Namespace) -> dict[str, Any]:
        from doorpass.errors import NotBuiltError

        raise NotBuiltError(f"'doorpass {command}' is not built yet")

    return handler


def lazy_handler(target: str) -> Handler:
    """A handler ``"package.module:function"`` imported when it runs, so ``--help`` stays fast."""

    def handler(args: argparse.Namespace) -> dict[str, Any]:
        import importlib

        module_name, _, function_name = target.partition(":")
        return getattr(importlib.import_module(module_name), function_name)(args)

    return handler
