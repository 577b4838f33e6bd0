"""Benchmark: collector rollouts per minute, model compiled per episode against once per worker.

Runs the collector's rollout (the real expert, rendered cameras) in one process two ways, each
episode both ways in turn (alternating which goes first) so both meet the same load:

- ``per episode`` (the baseline, how rollouts ran before): every episode builds its own world (the
  MuJoCo model compiled, the renderer made on the first frame), then closes it;
- ``per worker``: :func:`doorpass.expert.rollout.run_episode`, whose worker keeps its world for
  every episode under the same config (what a Ray rollout worker does).

Prints rollouts per minute of each (wall clock) and the CPU seconds per rollout (less disturbed by
other processes on a shared machine), the model compile and first-render seconds, and the load
average. Pinned to one core, like one rollout worker.

    MUJOCO_GL=egl .venv/bin/python bench/bench_rollout_compile.py [--episodes 3] [--time-limit 10]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("LP_NUM_THREADS", "1")

from doorpass.expert.rollout import EpisodeRunner, run_episode  # noqa: E402
from doorpass.sim.config import load_sim_config  # noqa: E402
from doorpass.sim.scene import draw_scene  # noqa: E402
from doorpass.sim.world import DoorWorld  # noqa: E402

SEED = 101
"""Collection seed of the episodes (outside ``doorpass.seeding.TUNING_SEEDS``)."""


def per_episode(config, index: int) -> tuple[float, float]:
    """(wall, CPU) seconds of one rollout that compiles its own model and makes its own renderer."""
    started, cpu = time.perf_counter(), time.process_time()
    runner = EpisodeRunner(config)
    try:
        runner.run("paper", "nominal", SEED, index, render=True)
    finally:
        runner.close()
    return time.perf_counter() - started, time.process_time() - cpu


def per_worker(config, index: int) -> tuple[float, float]:
    """(wall, CPU) seconds of one rollout on this process's kept world."""
    started, cpu = time.perf_counter(), time.process_time()
    run_episode(config, "paper", "nominal", SEED, index, render=True)
    return time.perf_counter() - started, time.process_time() - cpu


def setup_costs(config) -> dict[str, float]:
    """Seconds to compile the model and to render the first frame of a new world."""
    started = time.perf_counter()
    world = DoorWorld(config)
    compiled = time.perf_counter()
    world.reset(draw_scene(config, SEED))
    reset = time.perf_counter()
    world.render("head")
    rendered = time.perf_counter()
    world.close()
    return {"compile_s": compiled - started, "first_render_s": rendered - reset}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3, help="episodes of each kind (default: 3)")
    parser.add_argument(
        "--time-limit", type=float, default=10.0, help="simulated seconds per episode (default: 10; 60 is a whole one)"
    )
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    config = load_sim_config("paper", [f"episode.time_limit={args.time_limit:g}"])
    per_worker(config, args.episodes)  # the worker's world exists before timing, as on a busy worker
    seconds: dict[str, list[tuple[float, float]]] = {"per_episode": [], "per_worker": []}
    for index in range(args.episodes):
        # the same episode both ways, which goes first alternating, so neither always meets a warm cache
        order = (("per_episode", per_episode), ("per_worker", per_worker))
        for kind, rollout in order if index % 2 == 0 else order[::-1]:
            seconds[kind].append(rollout(config, index))
    figures = {}
    for kind, times in seconds.items():
        wall, cpu = sum(t[0] for t in times), sum(t[1] for t in times)
        figures[kind] = {
            "rollouts_per_minute": 60.0 * len(times) / wall,
            "mean_s": wall / len(times),
            "mean_cpu_s": cpu / len(times),
        }
    result = {
        "episodes": args.episodes,
        "time_limit_s": args.time_limit,
        **figures,
        "speedup": figures["per_worker"]["rollouts_per_minute"] / figures["per_episode"]["rollouts_per_minute"],
        **setup_costs(config),
        "load_average": os.getloadavg(),
    }
    print(f"{'model compiled':<16}{'rollouts/min':>14}{'mean s':>10}{'mean CPU s':>12}")
    for kind, label in (("per_episode", "per episode"), ("per_worker", "per worker")):
        row = figures[kind]
        print(f"{label:<16}{row['rollouts_per_minute']:>14.1f}{row['mean_s']:>10.2f}{row['mean_cpu_s']:>12.2f}")
    print(f"speedup {result['speedup']:.2f}x; compile {result['compile_s'] * 1e3:.0f} ms, "
          f"first render {result['first_render_s'] * 1e3:.0f} ms")
    print(f"uptime: {os.popen('uptime').read().strip()}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
