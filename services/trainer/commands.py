"""Sub-command of the learning service: ``train``."""

from __future__ import annotations

import argparse

from doorpass.commandline import (
    add_common,
    add_overrides,
    add_ray,
    add_tracking,
    non_negative_int,
    lazy_handler,
    positive_int,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    train = subparsers.add_parser("train", help="a training run tracked in MLflow")
    train.add_argument("--store", required=True, help="the zarr store to train on: a directory or s3://BUCKET/PREFIX")
    train.add_argument("--config", default="paper", help="train preset under configs/train (default: paper)")
    train.add_argument("--steps", type=positive_int, default=None, help="training steps (default: the preset's)")
    train.add_argument("--batch-size", type=positive_int, default=None, help="batch size (default: the preset's)")
    train.add_argument("--seed", type=non_negative_int, default=None, help="seed (default: the preset's, 0)")
    train.add_argument("--checkpoint-every", type=positive_int, default=None, help="steps between checkpoints")
    train.add_argument(
        "--init-from",
        default=None,
        metavar="RUN_OR_MODEL_URI",
        help="fine-tune from a run id, a runs:/ or models:/ URI, or a local checkpoint folder",
    )
    train.add_argument("--lora-rank", type=positive_int, default=None, help="train LoRA adapters of this rank")
    train.add_argument(
        "--workers", type=positive_int, default=1, help="data-parallel workers; > 1 runs a Ray Train job (default: 1)"
    )
    train.add_argument(
        "--run-name", default=None, help="MLflow run name; also tells runs of otherwise equal commands apart"
    )
    add_overrides(train)
    add_tracking(train)
    add_ray(train)
    add_common(train)
    train.set_defaults(handler=lazy_handler("doorpass.services.trainer.train:run"))
