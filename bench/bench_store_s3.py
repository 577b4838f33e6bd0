"""Does reading the store from object storage starve training? Data wait, S3 against local, cpu-small.

    .venv/bin/python bench/bench_store_s3.py [--steps 40] [--episodes 6] [--workers 1]

Starts an S3 server on a loopback port (moto's, ``moto[server]``), writes the same synthetic
180x240 episodes through the real store into a local directory and into ``s3://bench/store.zarr``,
then runs the trainer's own step (policy, AdamW, EMA, the trainer's loader; the ``Trainer`` of
``bench_train_dataloading.py``) on batches from each store, alternating in ``--rounds`` rounds so
that load from other processes falls on both alike.

It prints, for each store, steps per second and the fraction of step time spent waiting for the
next batch (target: under 10 %), the time to commit one episode to each, and ``uptime``. A
loopback server answers in about a millisecond where a real object store takes 10-50: the S3
figure is the client's and the store layout's cost, not a network's.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import boto3  # noqa: E402
import torch  # noqa: E402

from bench_train_dataloading import Trainer  # noqa: E402
from doorpass.data import EpisodeStore, StoreShapes  # noqa: E402
from doorpass.data.synthetic import synthetic_episode  # noqa: E402
from doorpass.policy.registry import make_policy  # noqa: E402
from doorpass.services.trainer.config import load_train_config, resolve_policy_config  # noqa: E402
from doorpass.services.trainer.data import batches, select_episodes, training_windows  # noqa: E402

BUCKET = "bench"


def start_s3_server() -> subprocess.Popen:
    """moto's S3 server on a free loopback port; sets the AWS_* variables the store reads."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = subprocess.Popen(
        [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    for _ in range(300):
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            time.sleep(0.1)
    os.environ.update(
        AWS_ACCESS_KEY_ID="bench", AWS_SECRET_ACCESS_KEY="bench", AWS_ENDPOINT_URL=f"http://127.0.0.1:{port}",
        AWS_REGION="us-east-1",
    )  # fmt: skip
    boto3.client("s3", endpoint_url=os.environ["AWS_ENDPOINT_URL"]).create_bucket(Bucket=BUCKET)
    return server


def write_store(location: str, episodes: int, steps: int, image_shape: tuple[int, int]) -> float:
    """Write the synthetic episodes into a new store at ``location``; mean seconds to commit one."""
    store = EpisodeStore.open_for_writing(location, StoreShapes.for_images(*image_shape), preset="bench")
    commit = 0.0
    for index in range(episodes):
        commit += store.write(synthetic_episode(0, index, steps=steps, image_size=image_shape)).commit_seconds
    return commit / episodes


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
    image_shape = tuple(policy_config.image_shape)

    server = start_s3_server()
    try:
        with tempfile.TemporaryDirectory() as scratch:
            locations = {"local": str(Path(scratch) / "store.zarr"), "s3": f"s3://{BUCKET}/store.zarr"}
            commit = {name: write_store(where, args.episodes, args.episode_steps, image_shape)
                      for name, where in locations.items()}  # fmt: skip
            trainers = {}
            for name, where in locations.items():
                episodes = select_episodes(where, config)
                windows = training_windows(where, episodes.keys, policy_config)
                torch.manual_seed(0)
                policy = make_policy(policy_config, windows.stats()).train()
                stream = batches(windows, config.batch_size, workers, config.data.prefetch_factor, seed=0)
                trainers[name] = Trainer(policy, stream)
            for trainer in trainers.values():
                trainer.run(args.warmup, timed=False)
            for _ in range(args.rounds):  # alternate, so a neighbour's load hits both alike
                for trainer in trainers.values():
                    trainer.run(args.steps // args.rounds)
            figures = {name: trainer.figures() for name, trainer in trainers.items()}
    finally:
        server.terminate()
        server.wait()

    print(f"cpu-small, batch {config.batch_size}, {workers} loader worker(s), {args.episodes} episodes x "
          f"{args.episode_steps} steps of {image_shape[0]}x{image_shape[1]} frames, {args.steps} steps after "
          f"{args.warmup} warm-up, {os.cpu_count()} cores")  # fmt: skip
    for name, (rate, wait) in figures.items():
        print(f"{name:>5} store: {rate:6.2f} steps/s, waiting {100 * wait:5.1f} % of step time, "
              f"commit {1000 * commit[name]:6.1f} ms per episode")  # fmt: skip
    print(f"s3 / local steps per second: {figures['s3'][0] / figures['local'][0]:.3f}")
    print("uptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    wait = figures["s3"][1]
    verdict = "meets" if wait < 0.10 else "misses"
    print(f"S3 data-wait fraction {100 * wait:.1f} % {verdict} the 10 % target", file=sys.stderr)


if __name__ == "__main__":
    main()
