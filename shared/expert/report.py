"""``doorpass expert``: run the expert alone and report how it did, stage by stage.

Episode ``i`` uses the scene of ``scene_seed(seed, i)``, as ``doorpass collect --seed`` would, so a
failing episode seen here is the one a collection with that seed would record. The cameras are not
rendered (the statistics need only the simulator state), except for the first episode when
``--video`` asks for it.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from typing import Any

import numpy as np

from doorpass.progress import progress
from doorpass.errors import DoorpassError
from doorpass.sim.config import SCENARIOS


class ExpertRunError(DoorpassError):
    """A ``doorpass expert`` argument names something that does not exist."""


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Handler of ``doorpass expert``; returns the summary."""
    from doorpass.expert.action_noise import ActionNoiseConfig
    from doorpass.expert.rollout import EpisodeRunner
    from doorpass.sim.config import load_sim_config

    if args.scenario not in SCENARIOS:
        raise ExpertRunError(f"unknown scenario '{args.scenario}' (known: {', '.join(SCENARIOS)})")
    sim_config = load_sim_config(args.preset, args.overrides)
    started = time.perf_counter()
    runner = EpisodeRunner(sim_config)
    episodes = []
    try:
        for index in progress(range(args.episodes), total=args.episodes, desc="expert", unit="episodes"):
            video = None
            if index == 0 and args.video:
                from doorpass.sim.video import EpisodeVideo

                video = EpisodeVideo(args.video, fps=sim_config.control.control_hz)
            try:
                episode = runner.run(
                    args.preset,
                    args.scenario,
                    args.seed,
                    index,
                    render=False,
                    video=video,
                    action_noise=ActionNoiseConfig(scale=args.action_noise),
                )
            finally:
                if video is not None:
                    video.close()
            episodes.append(episode)
    finally:
        runner.close()
    return summarize([e.meta for e in episodes], args, time.perf_counter() - started)


def summarize(metas: list, args: argparse.Namespace, seconds: float) -> dict[str, Any]:
    """The JSON-ready summary of a run of episodes (``EpisodeMeta`` list)."""
    successes = sum(m.success for m in metas)
    failures = Counter(m.failure for m in metas if not m.success)
    stages = Counter(m.failure.split(":", 1)[0] for m in metas if not m.success and m.failure)
    stats = [m.stats for m in metas]
    lengths = np.array([s["seconds"] for s in stats])

    def total(key: str) -> int:
        return int(sum(s[key] for s in stats))

    return {
        "episodes": len(metas),
        "successes": successes,
        "success_rate": successes / len(metas),
        "seed": args.seed,
        "preset": args.preset,
        "scenario": args.scenario,
        "action_noise": args.action_noise,
        "failures_by_stage": dict(stages.most_common()),
        "failures": dict(failures.most_common()),
        "failed_indices": [m.index for m in metas if not m.success],
        "episode_seconds": {
            "mean": float(lengths.mean()),
            "min": float(lengths.min()),
            "max": float(lengths.max()),
        },
        "recovered_episodes": sum(1 for m in metas if m.success and m.stats["recoveries"] > 0),
        "recoveries": total("recoveries"),
        "recovery_causes": dict(Counter(c for s in stats for c in s["recovery_causes"]).most_common()),
        "joint_limit_events": total("joint_limit_events"),
        "collision_events": total("collision_events"),
        "breaking_collisions": sum(1 for s in stats if s["breaking_contact"] is not None),
        "max_lateral_slip": float(max(s["max_lateral_slip"] for s in stats)),
        "mean_lateral_slip": float(np.mean([s["mean_lateral_slip"] for s in stats])),
        "max_door_angle": float(max(s["max_door_angle"] for s in stats)),
        "max_contact_force": float(max(s["max_contact_force"] for s in stats)),
        "video": args.video,
        "seconds": seconds,
    }
