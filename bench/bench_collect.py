"""Episodes per minute of the collector with one worker against two, on a local Ray.

    MUJOCO_GL=egl .venv/bin/python bench/bench_collect.py [--episodes 4] [--preset paper]

Both runs collect the same episodes (same seed and indices, so the same work) with the real
expert (``doorpass.expert.rollout.run_episode``) into fresh stores through the real collector.
The one-worker run is the baseline; the target is at least 1.8x with two workers on two cores.
A first one-episode collection starts Ray's worker processes so neither run pays for that.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import ray

from doorpass.data import StoreShapes
from doorpass.expert.rollout import run_episode
from doorpass.services.collector.collect import CollectionRequest, collect
from doorpass.sim.config import load_sim_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--seed", type=int, default=100)
    args = parser.parse_args()

    sim = load_sim_config(args.preset)
    shapes = StoreShapes.for_images(sim.images.height, sim.images.width)
    folder = Path(tempfile.mkdtemp())

    def run(name: str, episodes: int, workers: int, seed: int) -> dict:
        request = CollectionRequest(
            folder / f"{name}.zarr", episodes, workers, seed, args.preset, "nominal", sim, shapes
        )
        return collect(request, run_episode)

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        run("warmup", episodes=2, workers=2, seed=args.seed + 1)
        one = run("one", args.episodes, workers=1, seed=args.seed)
        two = run("two", args.episodes, workers=2, seed=args.seed)
    finally:
        ray.shutdown()
    assert one["fingerprint"] == two["fingerprint"], "the two runs must collect the same episodes"
    for label, summary in (("1 worker (baseline)", one), ("2 workers", two)):
        print(
            f"{label:20s} {summary['episodes_per_minute']:6.2f} episodes/min  ({summary['written']} episodes, "
            f"{summary['steps']} steps, {summary['seconds']:.1f} s, pack {100 * summary['pack_fraction']:.1f} % "
            f"and commit {100 * summary['commit_fraction']:.2f} % of rollout time)"
        )
    print(f"speedup              {two['episodes_per_minute'] / one['episodes_per_minute']:6.2f}x  (target >= 1.8x)")
    print(f"cpus seen by this process: {os.cpu_count()}, load average now: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
