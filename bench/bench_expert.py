"""Benchmark: the expert's own compute per control step (stage logic, scheduler, IK, MPC).

Runs expert episodes in the real world (cameras off) and times every control step's planning,
printed beside the simulation's own step (physics of one control period) measured in the same run,
the baseline. Median and 90th percentile in milliseconds. Pinned to one core; prints the load
average, since other processes on the core inflate every figure.

    MUJOCO_GL=egl .venv/bin/python bench/bench_expert.py [--episodes 3] [--seed 0] [--preset paper]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from doorpass.expert.config import ExpertConfig  # noqa: E402
from doorpass.expert.stages import DoorExpert  # noqa: E402
from doorpass.seeding import scene_seed  # noqa: E402
from doorpass.sim.config import load_sim_config  # noqa: E402
from doorpass.sim.scene import draw_scene  # noqa: E402
from doorpass.sim.world import DoorWorld  # noqa: E402

PARTS = ("stages", "scheduler", "ik", "mpc")


def measure(world: DoorWorld, expert: DoorExpert, seed: int, episodes: int) -> dict[str, list[float]]:
    """Milliseconds per control step of each planning part, their sum, and of ``world.step``."""
    times: dict[str, list[float]] = {p: [] for p in (*PARTS, "planner", "sim_step")}
    for index in range(episodes):
        world.reset(draw_scene(world.config, scene_seed(seed, index)))
        expert.reset()
        for _ in range(int(world.config.episode.time_limit / world.control_dt)):
            action = expert.act()
            for part in PARTS:
                times[part].append(expert.timing[part] * 1e3)
            times["planner"].append(sum(expert.timing[p] for p in PARTS) * 1e3)
            world.apply_action(action)
            started = time.perf_counter()
            world.step()
            times["sim_step"].append((time.perf_counter() - started) * 1e3)
            if expert.done or expert.failure is not None:
                break
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preset", default="paper")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    world = DoorWorld(load_sim_config(args.preset))
    expert = DoorExpert(world, ExpertConfig())
    times = measure(world, expert, args.seed, args.episodes)
    summary = {
        name: {"median_ms": float(np.median(v)), "p90_ms": float(np.percentile(v, 90)), "steps": len(v)}
        for name, v in times.items()
    }
    print(f"load average: {os.getloadavg()}")
    print(f"{'part':<10} {'median ms':>10} {'p90 ms':>8}")
    for name in (*PARTS, "planner", "sim_step"):
        print(f"{name:<10} {summary[name]['median_ms']:>10.3f} {summary[name]['p90_ms']:>8.3f}")
    ratio = summary["planner"]["median_ms"] / summary["sim_step"]["median_ms"]
    print(f"planner / simulation step (median): {ratio:.2f}")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
