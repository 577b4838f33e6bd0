"""What an evaluation writes to MLflow, and the figures it computes from its episodes.

Per (checkpoint, evaluation), on the training run at the checkpoint's training step, where the
evaluation's key (:func:`evaluation_key`) is its scenario (``nominal``), prefixed by a sim preset
other than ``paper`` (``wide-nominal``), followed by overridden denoising steps
(``nominal/ddim_10``) and by an evaluation seed other than the default (``nominal/seed_271828``):
each seed's scenes are a series of their own, so a held-out evaluation never overwrites, or mixes
with, the evaluations that chose the checkpoint:

* metrics ``eval/<key>/<name>``: ``success_rate``, ``handle_turned_rate``, ``unlatched_rate``,
  ``mean_max_door_angle`` (rad), ``mean_time_to_pass_s`` (successes only), ``breaking_collisions``,
  ``chunk_latency_p50_ms``, ``chunk_latency_p99_ms``, ``episodes``;
* artifacts under ``eval/step_<N>/<key>/``: ``outcomes.json`` (every episode) and,
  with videos, ``success.mp4`` and ``failure.mp4``;
* the tag :func:`scored_tag` holding a JSON record ``{"status": "done" | "error" | "claimed", ...}``:
  what has been scored lives in MLflow, so any evaluator, anywhere, sees it;
* over the ``paper`` preset's ``nominal`` scenario at the checkpoint's own denoising steps and the
  default seed (the evaluator service's protocol): metrics ``best_success_rate`` and
  ``best_success_step`` and the tag ``doorpass.eval.best_step``.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from doorpass.seeding import EVALUATION_SEED_DEFAULT
from doorpass.services.evaluator.sources import BEST_STEP_TAG
from doorpass.tracking import TrackingError, client, first_line

PRIMARY = "nominal"
"""The evaluation key whose success rate picks a run's best checkpoint (paper preset, nominal,
the default seed)."""


def evaluation_key(preset: str, scenario: str, denoise_steps: int | None, seed: int) -> str:
    """``nominal``, ``wide-nominal``, ``nominal/ddim_10``, ``nominal/seed_271828``: what names an
    evaluation's records (the seed only when it is not :data:`EVALUATION_SEED_DEFAULT`)."""
    key = scenario if preset == "paper" else f"{preset}-{scenario}"
    key += f"/ddim_{denoise_steps}" if denoise_steps else ""
    return key + (f"/seed_{seed}" if seed != EVALUATION_SEED_DEFAULT else "")


def scored_tag(key: str, step: int) -> str:
    """The run tag recording evaluation ``key`` of checkpoint ``step``."""
    return f"doorpass.eval.{key.replace('/', '.')}.step_{step:08d}"


def artifact_dir(key: str, step: int) -> str:
    return f"eval/step_{step:08d}/{key}"


def figures(outcomes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Success rate, how far failures got, time to pass, collisions and chunk latency."""
    n = len(outcomes)
    successes = [o for o in outcomes if o["success"]]
    chunks = np.array([s for o in outcomes for s in o["chunk_seconds"]], dtype=float) * 1000.0
    result: dict[str, Any] = {
        "episodes": n,
        "successes": len(successes),
        "success_rate": len(successes) / n if n else 0.0,
        "handle_turned_rate": sum(o["handle_turned"] for o in outcomes) / n if n else 0.0,
        "unlatched_rate": sum(o["unlatched"] for o in outcomes) / n if n else 0.0,
        "mean_max_door_angle": float(np.mean([o["max_door_angle"] for o in outcomes])) if n else 0.0,
        "mean_time_to_pass_s": float(np.mean([o["seconds"] for o in successes])) if successes else None,
        "breaking_collisions": sum(o["breaking_contact"] is not None for o in outcomes),
        "chunk_latency_p50_ms": float(np.percentile(chunks, 50)) if chunks.size else None,
        "chunk_latency_p99_ms": float(np.percentile(chunks, 99)) if chunks.size else None,
        "failures": dict(Counter(o["failure"] for o in outcomes if not o["success"]).most_common()),
    }
    return result


class EvaluationRecorder:
    """Writes evaluations into one training run."""

    def __init__(self, tracking_uri: str, run_id: str) -> None:
        self.run_id = run_id
        self._client = client(tracking_uri)

    def tag(self, key: str) -> dict[str, Any] | None:
        """The JSON record under tag ``key``, or ``None``."""
        text = self._call(lambda: self._client.get_run(self.run_id)).data.tags.get(key)
        return None if text is None else json.loads(text)

    def set_tag(self, key: str, record: Mapping[str, Any]) -> None:
        self._call(lambda: self._client.set_tag(self.run_id, key, json.dumps(dict(record), sort_keys=True)))

    def delete_tag(self, key: str) -> None:
        self._call(lambda: self._client.delete_tag(self.run_id, key))

    def record(
        self,
        step: int,
        key: str,
        seed: int,
        outcomes: Sequence[Mapping[str, Any]],
        videos: Mapping[str, bytes],
    ) -> dict[str, Any]:
        """Log evaluation ``key`` of the checkpoint of training step ``step``; returns its figures."""
        from mlflow.entities import Metric

        result = figures(outcomes)
        prefix = f"eval/{key}"
        now = int(time.time() * 1000)
        metrics = [
            Metric(f"{prefix}/{name}", float(value), now, step)
            for name, value in result.items()
            if isinstance(value, (int, float)) and value is not None and math.isfinite(value)
        ]
        folder = artifact_dir(key, step)
        with tempfile.TemporaryDirectory(prefix="doorpass-eval-") as scratch:
            root = Path(scratch)
            (root / "outcomes.json").write_text(
                json.dumps({"seed": seed, "evaluation": key, "figures": result, "episodes": list(outcomes)}, indent=1)
            )
            for name, data in videos.items():
                (root / f"{name}.mp4").write_bytes(data)
            self._call(lambda: self._client.log_batch(self.run_id, metrics=metrics))
            self._call(lambda: self._client.log_artifacts(self.run_id, scratch, folder))
        self.set_tag(
            scored_tag(key, step),
            {"status": "done", "episodes": result["episodes"], "seed": seed, "success_rate": result["success_rate"]},
        )
        if key == PRIMARY:
            self.update_best()
        return result

    def record_sweep(self, step: int, key: str, rows: Sequence[Mapping[str, Any]]) -> None:
        """Log a denoising-steps sweep of checkpoint ``step``: ``denoise_sweep.json`` (a table MLflow's
        UI shows) and ``denoise_sweep.png`` (success rate and chunk latency against the steps)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import pandas as pd

        table = pd.DataFrame(
            [
                {
                    "denoise_steps": r["denoise_steps"],
                    "success_rate": r["success_rate"],
                    "episodes": r["episodes"],
                    "chunk_latency_p50_ms": r["chunk_latency_p50_ms"],
                    "chunk_latency_p99_ms": r["chunk_latency_p99_ms"],
                }
                for r in rows
            ]
        ).sort_values("denoise_steps")
        folder = artifact_dir(key, step)
        figure, success_axis = plt.subplots(figsize=(5, 3.2), dpi=120)
        success_axis.plot(table["denoise_steps"], table["success_rate"], "o-", color="tab:blue")
        success_axis.set_xlabel("DDIM denoising steps at inference")
        success_axis.set_ylabel("success rate", color="tab:blue")
        success_axis.set_ylim(-0.05, 1.05)
        latency_axis = success_axis.twinx()
        latency_axis.plot(table["denoise_steps"], table["chunk_latency_p50_ms"], "s--", color="tab:red")
        latency_axis.set_ylabel("chunk latency p50, ms", color="tab:red")
        success_axis.set_title(f"step {step}, {key}, {int(table['episodes'].iloc[0])} episodes each")
        figure.tight_layout()
        self._call(lambda: self._client.log_table(self.run_id, data=table, artifact_file=f"{folder}/denoise_sweep.json"))
        self._call(lambda: self._client.log_figure(self.run_id, figure, f"{folder}/denoise_sweep.png"))
        plt.close(figure)

    def update_best(self) -> tuple[float, int] | None:
        """Recompute the run's best checkpoint from every nominal success rate logged so far."""
        from mlflow.entities import Metric, RunTag

        history = self._call(
            lambda: self._client.get_metric_history(self.run_id, f"eval/{PRIMARY}/success_rate")
        )
        if not history:
            return None
        best = max(history, key=lambda m: (m.value, m.step))  # ties: the later checkpoint
        now = int(time.time() * 1000)
        self._call(
            lambda: self._client.log_batch(
                self.run_id,
                metrics=[
                    Metric("best_success_rate", best.value, now, best.step),
                    Metric("best_success_step", float(best.step), now, best.step),
                ],
                tags=[RunTag(BEST_STEP_TAG, str(best.step))],
            )
        )
        return best.value, best.step

    def _call(self, request):
        try:
            return request()
        except Exception as error:  # MLflow raises many types (connection, REST, sqlalchemy)
            raise TrackingError(f"MLflow failed while recording an evaluation of run {self.run_id}: {first_line(error)}") from None
