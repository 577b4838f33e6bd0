"""Training speed and memory of a preset with bf16 autocast against float32, through the real trainer.

    .venv/bin/python bench/bench_train_bf16.py [--config paper] [--steps 300] [--batch-size 64]

Writes a store of synthetic 180x240 episodes through the real store, then runs ``doorpass train``
in this process twice on it, ``--set bf16=false`` (the baseline) and ``--set bf16=true``, each
its own MLflow run in a scratch sqlite database, and prints per mode: steps per second (median of
the logged ``train/samples_per_s`` over the steps after the first 10 % / batch size) and the peak
CUDA memory allocated. bf16 autocast only acts on CUDA: on a CPU both modes run float32 and the
script says so (useful only to check the script with small ``--steps``).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

import torch
from mlflow import MlflowClient

from doorpass.cli import main as doorpass
from doorpass.data import EpisodeStore, StoreShapes
from doorpass.data.synthetic import synthetic_episode
from doorpass.services.trainer.config import load_train_config, resolve_policy_config


def train(store: Path, tracking_uri: str, args: argparse.Namespace, bf16: bool) -> dict:
    command = [
        "train", "--store", str(store), "--config", args.config, "--steps", str(args.steps),
        "--batch-size", str(args.batch_size), "--checkpoint-every", str(10 * args.steps),
        "--set", f"bf16={str(bf16).lower()}", "--run-name", f"bf16-{bf16}", "--tracking-uri", tracking_uri, "--json",
    ]  # fmt: skip
    if torch.cuda.is_available():
        torch.cuda.reset_peak_memory_stats()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = doorpass(command)
    if code != 0:
        sys.exit(f"doorpass train failed (bf16={bf16})")
    summary = json.loads(out.getvalue().strip().splitlines()[-1])
    history = MlflowClient(tracking_uri).get_metric_history(summary["run_id"], "train/samples_per_s")
    rates = [m.value / args.batch_size for m in history if m.step > args.steps // 10]
    peak = torch.cuda.max_memory_allocated() / 2**30 if torch.cuda.is_available() else float("nan")
    return {"steps_per_s": statistics.median(rates), "peak_gib": peak, "final_loss": summary["final_loss"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="paper")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--episodes", type=int, default=4)
    args = parser.parse_args()
    image = resolve_policy_config(load_train_config(args.config)).image_shape
    device = torch.cuda.get_device_name() if torch.cuda.is_available() else "CPU (bf16 autocast inactive)"
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        os.chdir(folder)  # the trainer's work folder (checkpoints) is ./work
        store = EpisodeStore.open_for_writing(folder / "store.zarr", StoreShapes.for_images(*image), preset="bench")
        for index in range(args.episodes):
            store.write(synthetic_episode(0, index, steps=120, image_size=image))
        tracking_uri = f"sqlite:///{folder / 'mlflow.db'}"
        figures = {bf16: train(folder / "store.zarr", tracking_uri, args, bf16) for bf16 in (False, True)}
    print(f"{args.config}, batch {args.batch_size}, {args.steps} steps, {device}")
    for bf16, f in figures.items():
        label = "bf16 autocast" if bf16 else "float32 (baseline)"
        print(f"{label:>20}: {f['steps_per_s']:7.2f} steps/s, peak CUDA memory {f['peak_gib']:.2f} GiB, "
              f"final loss {f['final_loss']:.4f}")  # fmt: skip
    print(f"bf16 / float32 steps per second: {figures[True]['steps_per_s'] / figures[False]['steps_per_s']:.2f}")


if __name__ == "__main__":
    main()
