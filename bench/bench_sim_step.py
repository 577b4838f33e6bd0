"""Benchmark: one control step of the world with physics and all three cameras rendered.

Prints the median (and 10th percentile, less sensitive to other load on a shared machine) of each
part (physics of one control period, each camera's render) and of the total, against two baselines
measured in the same run: physics alone, and rendering with MuJoCo's default quality settings
(4x multisampling, fine tessellation, fine floor grid). Pinned to one core; prints the machine's
load average, since other processes on the core inflate every figure.

    MUJOCO_GL=egl .venv/bin/python bench/bench_sim_step.py [--steps 100] [--preset paper]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from doorpass.layout import ACTION_NAMES, CAMERAS, index  # noqa: E402
from doorpass.sim import DoorWorld, draw_scene, load_sim_config  # noqa: E402


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return (time.perf_counter() - start) * 1000.0


def _drive_action(world: DoorWorld, step: int) -> np.ndarray:
    """A moving command (base turning, an arm sweeping) so the physics is not at rest."""
    action = world.hold_action()
    action[index(ACTION_NAMES, "base_v")] = 0.2 * np.sin(step / 10)
    action[index(ACTION_NAMES, "base_omega")] = 0.4 * np.cos(step / 13)
    action[index(ACTION_NAMES, "left_arm_j1")] = 0.3 * np.sin(step / 7)
    return action


def measure(world: DoorWorld, steps: int) -> dict[str, dict[str, float]]:
    """Median and 10th percentile milliseconds of the physics step and each render over ``steps``."""
    parts: dict[str, list[float]] = {"physics": [], **{c: [] for c in CAMERAS}, "total": []}
    for step in range(steps + 5):
        world.apply_action(_drive_action(world, step))
        times = {"physics": _timed(world.step)}
        for camera in CAMERAS:
            times[camera] = _timed(lambda: world.render(camera))
        times["total"] = sum(times.values())
        if step >= 5:  # warm-up: contexts, caches
            for key, value in times.items():
                parts[key].append(value)
    return {key: _summary(values) for key, values in parts.items()}


def _summary(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "p10": float(np.percentile(values, 10))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--core", type=int, default=None, help="CPU core to pin to (default: the last one)")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        core = args.core if args.core is not None else sorted(os.sched_getaffinity(0))[-1]
        os.sched_setaffinity(0, {core})
    config = load_sim_config(args.preset)
    scene = draw_scene(config, 0)

    world = DoorWorld(config)
    world.reset(scene)
    ours = measure(world, args.steps)
    world.close()

    physics_only = DoorWorld(config)
    physics_only.reset(scene)
    alone = _summary(
        [
            _timed(lambda: (physics_only.apply_action(_drive_action(physics_only, i)), physics_only.step()))
            for i in range(args.steps)
        ]
    )

    defaults = DoorWorld(config)
    quality = defaults.model.vis.quality
    quality.offsamples, quality.numslices, quality.numstacks, quality.numquads = 4, 28, 16, 4
    defaults.model.geom_size[defaults.model.geom("floor").id, 2] = 0.1
    defaults.reset(scene)
    default_quality = measure(defaults, max(20, args.steps // 5))
    defaults.close()

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"control step = {world.substeps} physics substeps of {config.control.physics_dt * 1000:.1f} ms "
        f"+ 3 cameras {config.images.height}x{config.images.width}; {args.steps} steps on one core; "
        f"machine load average {load:.2f}"
    )
    print(f"{'part':<14}{'median ms':>11}{'p10 ms':>9}{'default-quality median ms':>28}")
    for key in ("physics", *CAMERAS, "total"):
        print(f"{key:<14}{ours[key]['median']:>11.2f}{ours[key]['p10']:>9.2f}{default_quality[key]['median']:>28.2f}")
    print(f"{'physics only':<14}{alone['median']:>11.2f}{alone['p10']:>9.2f}")
    print(
        json.dumps(
            {"step_ms": ours, "physics_only_ms": alone, "default_quality_ms": default_quality, "load_average": load}
        )
    )


if __name__ == "__main__":
    main()
