"""Benchmark: rollout throughput of the ``varied`` preset (a door of another shape every episode)
against ``paper`` (the same door every episode), side by side.

Runs the collector's rollout (the real expert, rendered cameras, one kept world per preset, as a
Ray rollout worker keeps it) for episode ``i`` of ``paper`` and then of ``varied`` (left-hinged
doors, the ones the expert opens), alternating
which goes first, so both meet the same load. A ``varied`` episode builds a new model and new
renderers for its door, which is what this measures. Episodes differ in length from door to door,
so the figure compared is CPU seconds per simulated second (and per episode, for the record);
pinned to one core, like one rollout worker. Prints both, their ratio and the load average.

    MUJOCO_GL=egl .venv/bin/python bench/bench_rollout_varied.py [--episodes 4] [--time-limit 20]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("LP_NUM_THREADS", "1")

from doorpass.expert.rollout import run_episode  # noqa: E402
from doorpass.sim.config import load_sim_config  # noqa: E402

SEED = 101
"""Collection seed of the episodes (outside ``doorpass.seeding.TUNING_SEEDS``)."""
PRESETS = ("paper", "varied")
LEFT_HINGED = ["randomization.geometry.hinge_sides=[left]"]
"""``varied`` is timed on left-hinged doors: the expert ends a right-hinged door's episode at once."""


def rollout(config, preset: str, index: int) -> tuple[float, float]:
    """(CPU s, simulated s) of one rendered rollout on this process's kept world for ``config``."""
    cpu = time.process_time()
    episode = run_episode(config, preset, "nominal", SEED, index, render=True)
    return time.process_time() - cpu, float(episode.meta.stats["seconds"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=4, help="episodes of each preset (default: 4)")
    parser.add_argument("--time-limit", type=float, default=20.0, help="simulated seconds at most per episode (default: 20)")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    limit = [f"episode.time_limit={args.time_limit:g}"]
    configs = {"paper": load_sim_config("paper", limit), "varied": load_sim_config("varied", limit + LEFT_HINGED)}
    for preset in PRESETS:  # each kept world exists before timing, as on a busy worker
        rollout(configs[preset], preset, args.episodes)
    totals = {p: [0.0, 0.0] for p in PRESETS}
    for index in range(args.episodes):
        order = PRESETS if index % 2 == 0 else PRESETS[::-1]
        for preset in order:
            cpu, simulated = rollout(configs[preset], preset, index)
            totals[preset][0] += cpu
            totals[preset][1] += simulated
    figures = {
        p: {"cpu_s_per_sim_s": cpu / simulated, "cpu_s_per_episode": cpu / args.episodes}
        for p, (cpu, simulated) in totals.items()
    }
    ratio = figures["varied"]["cpu_s_per_sim_s"] / figures["paper"]["cpu_s_per_sim_s"]
    for preset, row in figures.items():
        print(f"{preset:7s} {row['cpu_s_per_sim_s']:.4f} CPU s per simulated s, {row['cpu_s_per_episode']:.2f} CPU s per episode")
    print(f"varied / paper: {ratio:.3f} (throughput {100 * (1 / ratio - 1):+.1f} %); load average {os.getloadavg()[0]:.2f}")
    print(json.dumps({"episodes": args.episodes, "time_limit": args.time_limit, **figures, "ratio": ratio,
                      "load_average": os.getloadavg()[0]}))  # fmt: skip


if __name__ == "__main__":
    main()
