"""Sub-commands of the evaluation service: ``eval``, ``evaluator serve``, ``promote``."""

from __future__ import annotations

import argparse

from doorpass.commandline import (
    add_common,
    add_overrides,
    add_ray,
    add_tracking,
    lazy_handler,
    non_negative_float,
    non_negative_int,
    positive_int,
)
from doorpass.seeding import EVALUATION_SEED_DEFAULT


def register(subparsers: argparse._SubParsersAction) -> None:
    evaluate = subparsers.add_parser("eval", help="score a run's checkpoints (or a model) in simulation")
    source = evaluate.add_mutually_exclusive_group(required=True)
    source.add_argument("--run", metavar="RUN_ID", help="MLflow training run: metrics are logged back to it")
    source.add_argument(
        "--model", metavar="URI", help="a checkpoint folder, run id, runs:/ or models:/ URI (nothing is logged)"
    )
    evaluate.add_argument(
        "--checkpoint",
        default="latest",
        metavar="STEP|latest|all|best",
        help="which of the run's checkpoints (default: latest)",
    )
    add_episode_options(evaluate)
    evaluate.add_argument(
        "--scenario", default="nominal", help="nominal | disturbance | unseen_colors (default: nominal)"
    )
    evaluate.add_argument(
        "--denoise-steps",
        type=positive_int_list,
        default=None,
        metavar="K[,K...]",
        help="DDIM steps instead of the checkpoint's; several (100,30,20,10) sweep them on the same weights "
        "and log a table and a plot",
    )
    evaluate.add_argument("--videos", action="store_true", help="log a video of one success and one failure")
    add_overrides(evaluate)
    add_ray(evaluate)
    add_tracking(evaluate)
    add_common(evaluate)
    evaluate.set_defaults(handler=lazy_handler("doorpass.services.evaluator.evaluate:run"))

    evaluator = subparsers.add_parser("evaluator", help="the evaluation service")
    actions = evaluator.add_subparsers(dest="evaluator_command", metavar="ACTION", parser_class=type(evaluator))
    serve = actions.add_parser("serve", help="score every new checkpoint once, as it appears")
    serve.add_argument(
        "--every", type=positive_int, default=60, metavar="SECONDS", help="seconds between looks (default: 60)"
    )
    serve.add_argument(
        "--experiment", default=None, help="MLflow experiment to watch (default: $MLFLOW_EXPERIMENT_NAME or doorpass-train)"
    )
    serve.add_argument(
        "--scenarios", nargs="+", default=["nominal"], metavar="SCENARIO", help="scenarios to score (default: nominal)"
    )
    add_episode_options(serve)
    serve.add_argument("--videos", action="store_true", help="log a video of one success and one failure")
    serve.add_argument(
        "--once", action="store_true", help="score what is waiting now, then exit (instead of watching)"
    )
    add_overrides(serve)
    add_ray(serve)
    add_tracking(serve)
    add_common(serve)
    serve.set_defaults(handler=lazy_handler("doorpass.services.evaluator.serve:run"))

    promote = subparsers.add_parser(
        "promote",
        help="export a run's checkpoint, register it, score that artifact, move the alias if it clears the gate",
    )
    promote.add_argument("--run", required=True, metavar="RUN_ID", help="MLflow training run")
    promote.add_argument(
        "--checkpoint", default="latest", metavar="STEP|latest|best",
        help="which of the run's checkpoints (default: latest)",
    )
    promote.add_argument("--name", required=True, help="registered model name (created on first use)")
    promote.add_argument(
        "--alias", default="production", help="alias moved to the new version if it passes (default: production)"
    )
    promote.add_argument(
        "--quantize", choices=["int8", "fp32", "bf16", "fp16"], default="int8",
        help="precision of the deployment: int8 (calibrated on the run's store) or fp32 on ONNX Runtime "
        "(the CPU), bf16 or fp16 on PyTorch (a CUDA GPU, or a CPU with bfloat16 instructions) (default: int8)",
    )  # fmt: skip
    promote.add_argument(
        "--min-success", type=unit_interval, default=0.5, metavar="X",
        help="success rate (0 to 1) the version needs for the alias to move (default: 0.5)",
    )  # fmt: skip
    promote.add_argument("--store", default=None, help="store to calibrate int8 on (default: the run's training store)")
    add_episode_options(promote)
    promote.add_argument(
        "--scenario", default="nominal", help="nominal | disturbance | unseen_colors (default: nominal)"
    )
    add_overrides(promote)
    add_ray(promote)
    add_tracking(promote)
    add_common(promote)
    promote.set_defaults(handler=lazy_handler("doorpass.services.evaluator.promote:run"))


def add_episode_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--episodes", type=positive_int, default=10, help="rollouts per checkpoint (default: 10)")
    parser.add_argument(
        "--seed",
        type=non_negative_int,
        default=EVALUATION_SEED_DEFAULT,
        help=f"evaluation seed; must differ from the training data's collection seeds (default: {EVALUATION_SEED_DEFAULT})",
    )
    parser.add_argument("--preset", default="paper", help="sim preset under configs/sim (default: paper)")
    parser.add_argument("--workers", type=positive_int, default=1, help="parallel rollout workers (default: 1)")


def unit_interval(text: str) -> float:
    """A number from 0 to 1 (a success rate)."""
    value = non_negative_float(text)
    if value > 1:
        raise argparse.ArgumentTypeError(f"must be between 0 and 1, got {text}")
    return value


def positive_int_list(text: str) -> list[int]:
    """``"100,30,20,10"`` -> ``[100, 30, 20, 10]`` (each >= 1, no repeats)."""
    values = [positive_int(part.strip()) for part in text.split(",")]
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"repeats a value: {text}")
    return values
