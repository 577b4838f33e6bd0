"""``doorpass study``: the paper's ablation table as jobs on Ray, under one MLflow parent run.

Each row of :data:`ROWS` (the diffusion policy with separate encoders at 100/30/20/10 denoising
steps, with one shared encoder, and ACT) trains in a Ray task (``--cpus-per-row``, ``--gpus-per-row``)
that runs ``doorpass train`` as a process of its own wherever Ray places it; as each training
finishes, ``doorpass eval --checkpoint all`` scores the new run with rollout actors on the same
cluster. Rows run side by side as far as the cluster's resources allow, through the same contracts
a user relies on (the store, MLflow, the evaluator's seed check).
Each row's training run becomes a child of the study's parent run (MLflow's ``mlflow.parentRunId``
tag, so the UI nests them); the parent gets the table (``study.json``, shown by the UI, and
``study.md``) and one metric per row.

``--scale cpu`` (the default) trains each row's model at the size of the ``cpu-small`` presets for
``--steps`` steps, so the whole table finishes on a laptop; ``--scale paper`` trains the paper's
presets with the paper's protocol (100k steps, a checkpoint every 20k, each scored on 10 episodes).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

from doorpass.commandline import add_common, add_ray, add_tracking, non_negative_int, positive_int
from doorpass.data import EpisodeStore
from doorpass.data.location import store_location
from doorpass.errors import DoorpassError


@dataclass(frozen=True)
class StudyRow:
    """One row of the table: a train preset and ``--set`` changes, at each scale."""

    name: str
    """Short name (the child run's name and the row's metric, ``study/<name>/best_success_rate``)."""
    label: str
    """The row as the paper's table words it."""
    paper: tuple[str, tuple[str, ...]]
    """(train preset, overrides) at the paper's scale."""
    cpu: tuple[str, tuple[str, ...]]
    """(train preset, overrides) at CPU scale: the same change on a ``cpu-small`` sized model."""


def _steps(k: int) -> tuple[str, ...]:
    return (f"policy_overrides.num_train_timesteps={k}", f"policy_overrides.num_inference_steps={k}")


ROWS: tuple[StudyRow, ...] = (
    *(
        StudyRow(f"denoise-{k}", f"Diffusion (separate encoder denoising step {k})", (f"denoise-{k}", ()), ("cpu-small", _steps(k)))
        for k in (100, 30, 20, 10)
    ),
    StudyRow(
        "shared-encoder",
        "Diffusion (unified encoder denoising step 100)",
        ("shared-encoder", ()),
        ("cpu-small", ("policy_overrides.encoder.share_across_cameras=true", *_steps(100))),
    ),
    StudyRow("act", "ACT", ("act", ()), ("act", ("policy=act-cpu-small", "batch_size=32", "optimizer.lr=1.0e-4"))),
)
"""The paper's simulation table (its SmolVLA row needs a pretrained VLA, which is not part of this
project)."""

PAPER_PROTOCOL = {"steps": 100_000, "checkpoint_every": 20_000, "episodes": 10}
"""The paper's protocol: 100k steps, evaluate every 20k on 10 rollouts, report the best."""


class StudyError(DoorpassError):
    """A row's training or evaluation failed, or the study was asked for rows that do not exist."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("study", help="the paper's ablation table: train and score every row on Ray")
    parser.add_argument("--store", required=True, help="zarr store of expert episodes (every row trains on it)")
    parser.add_argument("--scale", choices=("cpu", "paper"), default="cpu", help="model and protocol scale (default: cpu)")
    parser.add_argument("--rows", nargs="+", default=None, metavar="ROW", help=f"rows to run (default: all: {', '.join(r.name for r in ROWS)})")
    parser.add_argument("--steps", type=positive_int, default=None, help="training steps per row (cpu default: 2000; paper: 100000)")
    parser.add_argument("--checkpoint-every", type=positive_int, default=None, help="steps between scored checkpoints")
    parser.add_argument("--episodes", type=positive_int, default=None, help="evaluation episodes per checkpoint (cpu: 4, paper: 10)")
    parser.add_argument("--eval-seed", type=non_negative_int, default=1_000_000, help="evaluation seed (default: 1000000)")
    parser.add_argument("--eval-workers", type=positive_int, default=1, help="rollout workers per row's evaluation (default: 1)")
    parser.add_argument("--cpus-per-row", type=positive_int, default=2, help="CPUs Ray reserves for each row (default: 2)")
    parser.add_argument("--gpus-per-row", type=float, default=0, help="GPUs Ray reserves for each row (default: 0)")
    parser.add_argument("--set", dest="train_overrides", action="append", default=[], metavar="KEY=VALUE", help="train config override for every row")
    parser.add_argument("--eval-set", dest="eval_overrides", action="append", default=[], metavar="KEY=VALUE", help="sim preset override for every evaluation")
    parser.add_argument("--name", default=None, help="the parent run's name (default: study-<scale>)")
    add_ray(parser)
    add_tracking(parser)
    add_common(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Handler of ``doorpass study``; returns the table as its summary."""
    from doorpass.cluster import cluster_address, ray_cluster
    from doorpass.tracking import client, experiment_id, resolve_tracking_uri

    rows = _chosen_rows(args.rows)
    EpisodeStore.open(args.store)  # refuses a missing store (or bad object storage settings) in one line
    tracking_uri = resolve_tracking_uri(args.tracking_uri)
    protocol = _protocol(args)
    mlflow_client = client(tracking_uri)
    parent = mlflow_client.create_run(
        experiment_id(tracking_uri),
        run_name=args.name or f"study-{args.scale}",
        tags={"doorpass.study.scale": args.scale, "doorpass.study.rows": ",".join(r.name for r in rows)},
    ).info.run_id
    mlflow_client.log_batch(parent, params=_params(protocol, args))
    started = time.perf_counter()
    table: dict[str, dict[str, Any]] = {}
    with ray_cluster(cluster_address(args.ray_address), num_cpus=max(args.cpus_per_row, os.cpu_count() or 1)) as address:
        import ray

        train = ray.remote(_doorpass).options(num_cpus=args.cpus_per_row, num_gpus=args.gpus_per_row)
        commands = {row.name: _row_commands(row, args, protocol, tracking_uri) for row in rows}
        here = os.getcwd()  # a row's work/ goes where the study was started, on a machine that has it
        pending = {train.remote(commands[row.name]["train"], here): row for row in rows}
        with ThreadPoolExecutor(max_workers=len(rows)) as pool:
            evaluations = {}
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                row = pending.pop(ready[0])
                trained = ray.get(ready[0])
                if "error" in trained:
                    table[row.name] = {"error": f"train: {trained['error']}"}
                    continue
                mlflow_client.set_tag(trained["run_id"], "mlflow.parentRunId", parent)
                evaluate = [*commands[row.name]["eval"], "--run", trained["run_id"], "--ray-address", address]
                evaluations[pool.submit(_doorpass, evaluate, here)] = (row, trained)
            for future in as_completed(evaluations):
                row, trained = evaluations[future]
                table[row.name] = _row_result(trained, future.result())
                print(f"study: {row.name}: {json.dumps(table[row.name])}", file=sys.stderr)
    ordered = [{"row": r.name, "label": r.label, **table[r.name]} for r in rows]
    _record_table(mlflow_client, parent, ordered)
    failed = [r for r in ordered if r.get("error")]
    mlflow_client.set_terminated(parent, status="FAILED" if failed else "FINISHED")
    if failed:
        names = ", ".join(r["row"] for r in failed)
        raise StudyError(f"study run {parent}: rows {names} failed (first: {failed[0]['error']})")
    return {"run_id": parent, "scale": args.scale, "rows": ordered, "tracking_uri": tracking_uri, "seconds": time.perf_counter() - started}


def _chosen_rows(names: list[str] | None) -> list[StudyRow]:
    if names is None:
        return list(ROWS)
    known = {r.name: r for r in ROWS}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise StudyError(f"unknown study row '{unknown[0]}' (rows: {', '.join(known)})")
    return [known[n] for n in names]


def _protocol(args: argparse.Namespace) -> dict[str, int]:
    base = PAPER_PROTOCOL if args.scale == "paper" else {"steps": 2000, "checkpoint_every": 2000, "episodes": 4}
    steps = args.steps or base["steps"]
    return {
        "steps": steps,
        "checkpoint_every": args.checkpoint_every or min(base["checkpoint_every"], steps),
        "episodes": args.episodes or base["episodes"],
    }


def _params(protocol: dict[str, int], args: argparse.Namespace) -> list:
    from mlflow.entities import Param

    values = {**protocol, "scale": args.scale, "store": store_location(args.store), "eval_seed": args.eval_seed,
              "train_overrides": json.dumps(args.train_overrides), "eval_overrides": json.dumps(args.eval_overrides)}  # fmt: skip
    return [Param(f"study.{k}", str(v)) for k, v in values.items()]


def _row_commands(row: StudyRow, args: argparse.Namespace, protocol: dict[str, int], tracking_uri: str) -> dict[str, list[str]]:
    """The ``doorpass train`` and ``doorpass eval`` argument lists of one row (eval's run id added later)."""
    preset, overrides = row.paper if args.scale == "paper" else row.cpu
    sets = [item for value in (*overrides, *args.train_overrides) for item in ("--set", value)]
    evals = [item for value in args.eval_overrides for item in ("--set", value)]
    train = ["train", "--store", store_location(args.store), "--config", preset, "--steps", str(protocol["steps"]),
             "--checkpoint-every", str(protocol["checkpoint_every"]), "--run-name", f"{args.name or 'study-' + args.scale}/{row.name}",
             *sets, "--tracking-uri", tracking_uri, "--json"]  # fmt: skip
    evaluate = ["eval", "--checkpoint", "all", "--episodes", str(protocol["episodes"]), "--seed", str(args.eval_seed),
                "--workers", str(args.eval_workers), *evals, "--tracking-uri", tracking_uri, "--json"]  # fmt: skip
    return {"train": train, "eval": evaluate}


def _row_result(trained: dict[str, Any], evaluated: dict[str, Any]) -> dict[str, Any]:
    """A row of the table from its training and evaluation summaries."""
    if "error" in evaluated:
        return {"run_id": trained["run_id"], "error": f"eval: {evaluated['error']}"}
    best = max(evaluated["checkpoints"], key=lambda c: (c["success_rate"], c["step"]))
    return {
        "run_id": trained["run_id"],
        "parameters": trained["parameters"],
        "final_loss": trained["final_loss"],
        "best_success_rate": best["success_rate"],
        "best_step": best["step"],
        "episodes": best["episodes"],
        "chunk_latency_p50_ms": best["chunk_latency_p50_ms"],
        "curve": [[c["step"], c["success_rate"]] for c in evaluated["checkpoints"]],
    }


def _doorpass(argv: list[str], folder: str) -> dict[str, Any]:
    """Run ``doorpass ARGV`` (ending in --json) in ``folder`` (where its ``work/`` goes), or where
    this process runs if this machine has no such folder; its summary, or ``{"error": its last
    stderr line}``."""
    cwd = folder if os.path.isdir(folder) else None
    done = subprocess.run([sys.executable, "-m", "doorpass.cli", *argv], capture_output=True, text=True, cwd=cwd)
    lines = done.stdout.strip().splitlines()
    if done.returncode != 0 or not lines:
        errors = [line for line in done.stderr.strip().splitlines() if line.strip()]
        return {"error": errors[-1] if errors else f"exit {done.returncode}"}
    return json.loads(lines[-1])


def _record_table(mlflow_client, parent: str, rows: list[dict[str, Any]]) -> None:
    import pandas as pd
    from mlflow.entities import Metric

    columns = ("row", "label", "best_success_rate", "best_step", "episodes", "chunk_latency_p50_ms", "parameters", "run_id", "error")
    table = pd.DataFrame([{c: r.get(c) for c in columns} for r in rows])
    mlflow_client.log_table(parent, data=table, artifact_file="study.json")
    lines = ["| " + " | ".join(columns[:-1]) + " |", "|" + " --- |" * (len(columns) - 1)]
    lines += ["| " + " | ".join(str(r.get(c, "")) for c in columns[:-1]) + " |" for r in rows]
    mlflow_client.log_text(parent, "\n".join(lines) + "\n", "study.md")
    now = int(time.time() * 1000)
    metrics = [Metric(f"study/{r['row']}/best_success_rate", float(r["best_success_rate"]), now, 0) for r in rows if "best_success_rate" in r]
    if metrics:
        mlflow_client.log_batch(parent, metrics=metrics)
