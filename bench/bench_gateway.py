"""Observation in -> chunk out through the gateway over loopback zenoh, beside the same model in-process.

Serves a preset's model (random weights and statistics) with a real ``doorpass gateway serve``
process, and drives it from this process as a stepped robot: each observation asks for a chunk and
waits for it. Per chunk it times

* ``wire``: observation published -> the chunk answering it received (what a robot waits for);
* ``in-process``: the same model's ``observe`` + ``predict`` on the same observations in this
  process (the baseline, measured in the same run, same thread count);
* ``gateway``: arrival of the observation -> publication of its chunk, as the gateway's status
  reports it (warm-up included);
* ``codec``: encoding plus decoding one observation message;

and the rate at which the gateway refuses malformed messages (10,000 of them, published as fast as
this process can). It prints p50 / p99 and the load average beside them.

    .venv/bin/python bench/bench_gateway.py [--preset state|cpu-small] [--chunks 50] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="state", help="policy preset (default: state)")
    parser.add_argument("--chunks", type=int, default=50)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    os.environ["OMP_NUM_THREADS"] = str(args.threads)
    torch.set_num_threads(args.threads)

    from doorpass.policy import load_policy_config, make_policy
    from doorpass.policy.checkpoint import save_policy
    from doorpass.policy.normalize import FeatureStats
    from doorpass.robot_sim import RobotLink
    from doorpass.runtime import load_predictor, policy_observation
    from doorpass.wire import EpisodeMark, Observation, SessionConfig, decode_observation, encode_observation, open_session

    config = load_policy_config(args.preset)
    rng = np.random.default_rng(0)
    dims = {"state": config.state_dim, "action": config.action_dim, "privileged": config.privileged_dim}
    stats = {k: FeatureStats.from_array(rng.normal(size=(50, d)) * 0.3) for k, d in dims.items()}
    with tempfile.TemporaryDirectory() as scratch:
        folder = save_policy(Path(scratch) / "model", make_policy(config, stats).eval())
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        endpoint = f"tcp/127.0.0.1:{port}"
        gateway = subprocess.Popen(
            [sys.executable, "-m", "doorpass.cli", "gateway", "serve", "--model", str(folder), "--robot", "bench",
             "--listen", endpoint, "--watchdog-ms", "60000"],
            stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL, env=dict(os.environ),
        )
        link = RobotLink("bench", SessionConfig(connect=(endpoint,)))
        try:
            link.open(120)
            observations = [_observation(config, i, rng) for i in range(args.chunks + 5)]
            session = 42
            wire = []
            for i, (state, privileged, images) in enumerate(observations):
                sent = Observation("bench", session, i, time.time_ns(), EpisodeMark(0, 0, i), True, state, privileged, images)
                started = time.perf_counter()
                link.publish(sent)
                while True:
                    chunk, arrival = link.next_chunk(60)
                    if not chunk.safe_stop and chunk.answers.seq == i:
                        break
                wire.append(arrival - started)
            inside = link.status()["latency_ms"]  # the gateway's own view: arrival -> publication
            codec = []
            for state, privileged, images in observations:
                sent = Observation("bench", session, 0, 0, EpisodeMark(0, 0, 0), True, state, privileged, images)
                started = time.perf_counter()
                decode_observation(encode_observation(sent))
                codec.append(time.perf_counter() - started)
            garbage = [b"X" + rng.bytes(200) for _ in range(10_000)]
            before = link.status()["rejected_total"]
            sender = open_session(SessionConfig(connect=(endpoint,)))
            started = time.perf_counter()
            for message in garbage:
                sender.put("doorpass/bench/observation", message)
            while link.status()["rejected_total"] - before < len(garbage):
                time.sleep(0.01)
            refusals_per_s = len(garbage) / (time.perf_counter() - started)
            sender.close()
        finally:
            link.close()
            gateway.terminate()
            gateway.wait(timeout=60)
        predictor = load_predictor(folder)
        generator = torch.Generator().manual_seed(0)
        local = []
        for state, privileged, images in observations:
            environment = {"state": state, **images}
            started = time.perf_counter()
            predictor.observe(policy_observation(config, environment, privileged))
            predictor.predict(generator)
            local.append(time.perf_counter() - started)
    skip = 5  # warm-up: the first chunks of a fresh process
    rows = {
        "wire (obs published -> chunk received)": wire[skip:],
        "in-process (observe + predict)": local[skip:],
        "codec (encode + decode one observation)": codec[skip:],
    }
    print(f"preset {args.preset}, {len(config.cameras)} cameras {tuple(config.image_shape)}, {args.threads} threads, "
          f"{len(wire) - skip} chunks, load average {os.getloadavg()[0]:.2f}")
    for name, values in rows.items():
        ms = np.asarray(values) * 1000
        print(f"  {name:42s} p50 {np.percentile(ms, 50):8.2f} ms   p99 {np.percentile(ms, 99):8.2f} ms")
    print(f"  {'gateway (obs arrival -> chunk published)':42s} p50 {inside['p50']:8.2f} ms   p99 {inside['p99']:8.2f} ms"
          "   (its status, warm-up included)")
    transport = np.percentile(np.asarray(wire[skip:]) * 1000, 50) - inside["p50"]
    print(f"  transport (wire - gateway) at p50: {transport:.2f} ms; malformed messages refused: {refusals_per_s:,.0f} per s")
    print(json.dumps({"preset": args.preset, "wire_p50_ms": float(np.percentile(wire[skip:], 50) * 1000),
                      "local_p50_ms": float(np.percentile(local[skip:], 50) * 1000), "refusals_per_s": refusals_per_s,
                      "load_average": os.getloadavg()[0]}))


def _observation(config, index: int, rng: np.random.Generator):
    state = rng.uniform(0.0, 0.5, 20).astype(np.float32)
    privileged = rng.uniform(0.0, 0.5, 10).astype(np.float32)
    images = {c: rng.integers(0, 256, (*config.image_shape, 3), dtype=np.uint8) for c in config.cameras}
    return state, privileged, images


if __name__ == "__main__":
    main()
