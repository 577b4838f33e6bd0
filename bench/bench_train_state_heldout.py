"""Does the ``state`` preset learn the expert? Action error on held-out episodes after training.

    .venv/bin/doorpass collect --store work/expert.zarr --episodes 12 --workers 2
    .venv/bin/python bench/bench_train_state_heldout.py --store work/expert.zarr [--holdout 2] [--steps N]

Splits the store's episodes into a training store and a held-out store (the last ``--holdout``
successful episodes; both written through the real store). Then trains ``doorpass train --config state`` on the
first with the real command and MLflow (sqlite in a scratch folder), then predicts every held-out
window with the EMA weights (10 DDIM steps) and prints the error of the T_a executed actions in
the policy's normalized units (min-max: the training range maps to [-1, 1]) against a baseline in
the same run: always predicting the training set's mean action.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

from doorpass.data import EpisodeStore
from doorpass.data.windows import WindowDataset
from doorpass.layout import ACTION_NAMES
from doorpass.policy.checkpoint import load_policy

GROUPS = {
    "base": [i for i, n in enumerate(ACTION_NAMES) if n.startswith("base_")],
    "lift": [ACTION_NAMES.index("lift")],
    "arms": [i for i, n in enumerate(ACTION_NAMES) if n.startswith(("left_", "right_"))],
}
"""Action entries by body part (:data:`doorpass.layout.ACTION_NAMES`)."""


def split(source: Path, folder: Path, holdout: int) -> tuple[Path, Path, list[str]]:
    store = EpisodeStore.open(source)
    keys = store.keys("success")
    if len(keys) <= holdout:
        sys.exit(f"store {source} has {len(keys)} successful episodes; need more than --holdout {holdout}")
    paths = folder / "train.zarr", folder / "heldout.zarr"
    targets = [EpisodeStore.open_for_writing(p, store.shapes, preset="bench") for p in paths]
    for position, key in enumerate(keys):
        targets[position >= len(keys) - holdout].write(store.read_episode(key))
    return paths[0], paths[1], keys[-holdout:]


def evaluate(checkpoint: Path, heldout: Path, batch: int = 256) -> dict[str, float]:
    policy = load_policy(checkpoint)
    c = policy.config
    windows = WindowDataset(EpisodeStore.open(heldout), c)
    executed = slice(c.current_index, c.current_index + c.n_action_steps)
    errors, baseline = [], []
    mean = policy.normalizer.normalize("action", torch.tensor(policy.stats["action"].mean, dtype=torch.float32))
    generator = torch.Generator().manual_seed(0)
    loader = torch.utils.data.DataLoader(windows, batch_size=batch)
    for sample in loader:
        obs = {k: sample[k] for k in ("state", "privileged") if k in sample}
        truth = policy.normalizer.normalize("action", sample["action"])[:, executed]
        keep = ~sample["action_is_pad"][:, executed]
        with torch.no_grad():
            chunk = policy.predict_chunk(obs, generator=generator)
            guess = policy.normalizer.normalize("action", chunk)[:, executed]
        errors.append((guess - truth)[keep])
        baseline.append((mean - truth)[keep])
    e, b = torch.cat(errors), torch.cat(baseline)
    figures = {"policy_rmse": float(e.pow(2).mean().sqrt()), "mean_action_rmse": float(b.pow(2).mean().sqrt())}
    for name, dims in GROUPS.items():
        figures[f"policy_rmse_{name}"] = float(e[:, dims].pow(2).mean().sqrt())
    figures["windows"] = len(windows)
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", required=True, type=Path)
    parser.add_argument("--holdout", type=int, default=2)
    parser.add_argument("--steps", type=int, default=None, help="training steps (default: the state preset's)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        train_store, heldout_store, held = split(args.store, folder, args.holdout)
        command = [sys.executable, "-m", "doorpass.cli", "train", "--store", str(train_store), "--config", "state",
                   "--tracking-uri", f"sqlite:///{folder / 'mlflow.db'}", "--json"]  # fmt: skip
        if args.steps:
            command += ["--steps", str(args.steps)]
        env = dict(os.environ, OMP_NUM_THREADS="1")
        done = subprocess.run(command, cwd=folder, capture_output=True, text=True, env=env)
        if done.returncode != 0:
            sys.exit(done.stderr[-3000:])
        summary = json.loads(done.stdout.strip().splitlines()[-1])
        figures = evaluate(Path(summary["checkpoint"]) / "policy", heldout_store)
    print(f"state preset, {summary['steps']} steps on {summary['episodes']} episodes, "
          f"final loss {summary['final_loss']:.4f}, {summary['seconds']:.0f} s; held out: {', '.join(held)} "
          f"({figures['windows']} windows)")  # fmt: skip
    print(f"held-out action RMSE, normalized units: policy {figures['policy_rmse']:.4f} "
          f"(base {figures['policy_rmse_base']:.4f}, lift {figures['policy_rmse_lift']:.4f}, "
          f"arms {figures['policy_rmse_arms']:.4f}); baseline mean action {figures['mean_action_rmse']:.4f}")  # fmt: skip


if __name__ == "__main__":
    main()
