"""Does data loading starve training? Fraction of step time spent waiting for a batch, cpu-small.

    .venv/bin/python bench/bench_train_dataloading.py [--steps 40] [--episodes 6] [--workers 1]

Writes a store of synthetic 180x240 episodes through the real store, then runs the trainer's own
step (policy, AdamW, EMA, the trainer's loader over the store) twice in this process:

* **store**: batches from :func:`doorpass.services.trainer.data.batches` reading the store with
  ``--workers`` DataLoader workers (the preset's ``data.num_workers`` by default);
* **baseline**: the same steps on batches already in memory (8 batches drawn once from the same
  loader, cycled).

The two alternate in ``--rounds`` rounds so that load from other processes falls on both.

It prints, for each, steps per second and the fraction of step time spent waiting for the next
batch (target for the store: under 10 %). Threads: one per library, as in the tests.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

from doorpass.data import EpisodeStore, StoreShapes  # noqa: E402
from doorpass.data.synthetic import synthetic_episode  # noqa: E402
from doorpass.policy.ema import EMA  # noqa: E402
from doorpass.policy.registry import make_policy  # noqa: E402
from doorpass.services.trainer.config import load_train_config, resolve_policy_config  # noqa: E402
from doorpass.services.trainer.data import batches, select_episodes, training_windows  # noqa: E402
from doorpass.services.trainer.loop import LossModule  # noqa: E402
from doorpass.services.trainer.optim import build_optimizer  # noqa: E402


class Trainer:
    """The trainer's step on one policy, timing the wait for each batch and the whole step."""

    def __init__(self, policy, stream):
        self.policy, self.stream = policy, stream
        self.module = LossModule(policy)
        self.optimizer = build_optimizer(policy.parameters(), 1e-4, (0.95, 0.999), 1e-6)
        self.ema = EMA(policy)
        self.steps, self.waited, self.total = 0, 0.0, 0.0

    def run(self, steps: int, timed: bool = True) -> None:
        for _ in range(steps):
            started = time.perf_counter()
            batch = next(self.stream)
            got = time.perf_counter()
            loss = self.module(batch)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            self.ema.update(self.policy)
            if timed:
                self.steps += 1
                self.waited += got - started
                self.total += time.perf_counter() - started

    def figures(self) -> tuple[float, float]:
        """(steps per second, fraction of step time spent waiting for data)."""
        return self.steps / self.total, self.waited / self.total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=4, help="alternating measurement rounds")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--episode-steps", type=int, default=120)
    parser.add_argument("--workers", type=int, default=None, help="DataLoader workers (default: the preset's)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = load_train_config("cpu-small")
    policy_config = resolve_policy_config(config)
    workers = config.data.num_workers if args.workers is None else args.workers

    with tempfile.TemporaryDirectory() as scratch:
        path = Path(scratch) / "store.zarr"
        store = EpisodeStore.open_for_writing(path, StoreShapes.for_images(*policy_config.image_shape), preset="bench")
        for index in range(args.episodes):
            store.write(synthetic_episode(0, index, steps=args.episode_steps, image_size=policy_config.image_shape))
        episodes = select_episodes(str(path), config)
        windows = training_windows(path, episodes.keys, policy_config)
        stats = windows.stats()

        def fresh_policy():
            torch.manual_seed(0)
            return make_policy(policy_config, stats).train()

        def loader(num_workers):
            return batches(windows, config.batch_size, num_workers, config.data.prefetch_factor, seed=0)

        # 8 batches cycled: 0.9 GB of frames, enough to defeat caches, small enough to stay in RAM
        in_memory = itertools.cycle(list(itertools.islice(loader(0), 8)))
        baseline, from_store = Trainer(fresh_policy(), in_memory), Trainer(fresh_policy(), loader(workers))
        for trainer in (baseline, from_store):
            trainer.run(args.warmup, timed=False)
        # alternate rounds, so a neighbour's load on the shared cores hits both alike
        for _ in range(args.rounds):
            for trainer in (baseline, from_store):
                trainer.run(args.steps // args.rounds)
        (base_rate, base_wait), (store_rate, store_wait) = baseline.figures(), from_store.figures()

    print(f"cpu-small, batch {config.batch_size}, {args.episodes} episodes x {args.episode_steps} steps "
          f"of 180x240 frames, {args.steps} steps after {args.warmup} warm-up, {os.cpu_count()} cores")  # fmt: skip
    print(f"baseline (batches in memory): {base_rate:6.2f} steps/s, waiting {100 * base_wait:5.1f} % of step time")
    print(f"store, {workers} loader worker(s): {store_rate:6.2f} steps/s, waiting {100 * store_wait:5.1f} % of step time")
    print(f"store / baseline steps per second: {store_rate / base_rate:.3f}")
    verdict = "meets" if store_wait < 0.10 else "misses"
    print(f"data-wait fraction {100 * store_wait:.1f} % {verdict} the 10 % target", file=sys.stderr)


if __name__ == "__main__":
    main()
