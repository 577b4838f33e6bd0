"""``doorpass robot sim``: the simulated robot's episodes over zenoh, and their summary."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np

from doorpass.progress import progress
from doorpass.layout import CAMERAS
from doorpass.robot_sim.link import RobotLink
from doorpass.robot_sim.robot import SimRobot, SimRobotError
from doorpass.sim.config import SCENARIOS
from doorpass.wire import SessionConfig, check_robot_id


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Handler of ``doorpass robot sim``; returns the summary."""
    from doorpass.sim.env import DoorPassEnv

    robot_id = check_robot_id(args.robot)
    if args.scenario not in SCENARIOS:
        raise SimRobotError(f"unknown scenario '{args.scenario}' (known: {', '.join(SCENARIOS)})")
    link = RobotLink(robot_id, SessionConfig(connect=tuple(args.connect), file=args.config))
    started = time.perf_counter()
    link.open(args.wait_s)
    try:
        model = link.status()["model"]
        env = DoorPassEnv(args.preset, args.scenario, tuple(args.overrides), cameras=_cameras(model))
        try:
            _check_image_shape(env, model)
            robot = SimRobot(link, env, args.wait_s)
            mode = "realtime" if args.realtime else "stepped"
            results = []
            for index in progress(range(args.episodes), args.episodes, f"robot sim ({mode})", unit="episodes"):
                results.append(robot.run_episode(args.seed, index, args.realtime))
                outcome = results[-1]
                print(
                    f"robot sim: episode {index} {'passed' if outcome.success else 'failed'} "
                    f"({outcome.failure or 'success'}, {outcome.seconds:.1f} s simulated)",
                    file=sys.stderr,
                )
        finally:
            env.close()
    finally:
        link.close()
    latencies = np.array([s for r in results for s in r.latency_s]) * 1000.0
    successes = sum(r.success for r in results)
    return {
        "robot": robot_id,
        "mode": mode,
        "episodes": len(results),
        "successes": successes,
        "success_rate": successes / len(results),
        "seed": args.seed,
        "preset": args.preset,
        "scenario": args.scenario,
        "model": {key: model[key] for key in ("name", "version", "alias")},
        "latency_ms": {
            "p50": float(np.percentile(latencies, 50)) if latencies.size else None,
            "p99": float(np.percentile(latencies, 99)) if latencies.size else None,
            "count": int(latencies.size),
        },
        "outcomes": [r.to_json() for r in results],
        "seconds": time.perf_counter() - started,
    }


def _cameras(model: dict[str, Any]) -> tuple[str, ...]:
    cameras = tuple(model["cameras"])
    unknown = [c for c in cameras if c not in CAMERAS]
    if unknown:
        raise SimRobotError(f"the served model reads camera '{unknown[0]}', which the simulated robot lacks ({', '.join(CAMERAS)})")
    return cameras


def _check_image_shape(env: Any, model: dict[str, Any]) -> None:
    shape = (env.config.images.height, env.config.images.width)
    if model["cameras"] and tuple(model["image_shape"]) != shape:
        h, w = model["image_shape"]
        raise SimRobotError(
            f"the served model takes {h}x{w} frames; preset renders {shape[0]}x{shape[1]} "
            "(pick the preset the model was trained on, or --set images.height=... images.width=...)"
        )
