"""Observation in -> chunk out: the plain eager model against the runtime's predictors, steady state.

Per preset (random weights and statistics; three 180x240 cameras where the preset has cameras),
each predictor runs an episode through :class:`doorpass.runtime.PolicyAdapter`, as the evaluator
drives it: one new observation per control step, a chunk every T_a steps. Per chunk it times

* ``obs->chunk``: the control step that predicts the chunk (its observation in, the chunk out):
  what the robot waits for;
* ``per chunk``: the T_a control steps up to and including it: the compute one chunk costs, every
  frame's encoding included wherever it happened;

and prints p50 / p99 over ``--chunks`` chunks with the speed-up against the first predictor (the
plain model, which re-encodes the whole T_o window every chunk), measured in the same run, and the
load average beside them. Other rows join by adding a :class:`PredictorFactory` to
:data:`PREDICTORS`. ``--device cuda`` runs the PyTorch rows on the GPU (the half-precision rows with
their denoising captured as a CUDA graph) and leaves out the ONNX rows, which run on the CPU only.

    .venv/bin/python bench/bench_runtime.py [--presets paper lerobot cpu-small state] [--threads 2] [--chunks 20] [--device cpu]
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from doorpass.policy import DiffusionPolicy, load_policy_config, make_policy
from doorpass.policy.normalize import FeatureStats
from doorpass.runtime import CachedTorchPredictor, ChunkPredictor, PolicyAdapter, TorchPredictor


@dataclass(frozen=True)
class PredictorFactory:
    """A named way to build a predictor from an eval-mode diffusion policy; the first is the baseline."""

    name: str
    build: Callable[[DiffusionPolicy], ChunkPredictor]
    cpu_only: bool = False


def _half(precision: str) -> Callable[[DiffusionPolicy], ChunkPredictor]:
    """The cached predictor in ``precision`` on a copy of the policy (it casts the one it is given)."""
    return lambda policy: CachedTorchPredictor(copy.deepcopy(policy), precision)


def _onnx(precision: str) -> Callable[[DiffusionPolicy], ChunkPredictor]:
    """The policy exported as a deployment artifact (``docs/runtime.md``) on ONNX Runtime with the
    bench's threads; int8 is calibrated on a synthetic store of the policy's shapes (its timing does
    not depend on what the calibration saw)."""

    def build(policy: DiffusionPolicy) -> ChunkPredictor:
        from doorpass.data import EpisodeStore, StoreShapes
        from doorpass.data.synthetic import synthetic_episode
        from doorpass.policy.checkpoint import save_policy
        from doorpass.runtime.export import Calibration, export_deployment
        from doorpass.runtime.onnx_predictor import OnnxPredictor

        folder = Path(tempfile.mkdtemp(prefix=f"{precision}-", dir=_SCRATCH.name))
        save_policy(folder / "checkpoint", policy)
        calibration = None
        if precision == "int8":
            image = tuple(policy.config.image_shape)
            store = EpisodeStore.open_for_writing(folder / "store.zarr", StoreShapes.for_images(*image), preset="bench")
            for index in range(2):
                store.write(synthetic_episode(0, index, steps=24, image_size=image))
            calibration = Calibration(folder / "store.zarr", windows=16, check_windows=0)
        export_deployment(folder / "checkpoint", folder / "deployment", precision, calibration)
        return OnnxPredictor(folder / "deployment", intra_op_num_threads=torch.get_num_threads())

    return build


_SCRATCH = tempfile.TemporaryDirectory(prefix="bench-runtime-")
"""Where the ONNX rows' checkpoints, stores and artifacts live while the bench runs."""

PREDICTORS: list[PredictorFactory] = [
    PredictorFactory("torch eager, plain", TorchPredictor),
    PredictorFactory("torch eager, cached", CachedTorchPredictor),
    PredictorFactory("torch cached, bf16", _half("bf16")),
    PredictorFactory("onnx runtime fp32", _onnx("fp32"), cpu_only=True),
    PredictorFactory("onnx runtime int8", _onnx("int8"), cpu_only=True),
]


def _stats(config) -> dict[str, FeatureStats]:
    dims = {"state": config.state_dim, "action": config.action_dim}
    if config.use_privileged:
        dims["privileged"] = config.privileged_dim
    return {k: FeatureStats(min=(-1.0,) * d, max=(1.0,) * d, mean=(0.0,) * d, std=(1.0,) * d) for k, d in dims.items()}


def _observations(config, count: int, seed: int = 0) -> list[tuple[dict[str, np.ndarray], np.ndarray]]:
    """``count`` random environment observations ({camera: (H, W, 3) uint8, "state": (20,)}, and
    the privileged state) of ``config``'s cameras."""
    rng = np.random.default_rng(seed)
    steps = []
    for _ in range(count):
        obs = {c: rng.integers(0, 256, (*config.image_shape, 3), dtype=np.uint8) for c in config.cameras}
        obs["state"] = rng.normal(size=config.state_dim).astype(np.float32)
        steps.append((obs, rng.normal(size=config.privileged_dim).astype(np.float32)))
    return steps


def _episode_ms(
    predictor: ChunkPredictor, observations: list[tuple[dict[str, np.ndarray], np.ndarray]], t_a: int
) -> tuple[list[float], list[float]]:
    """Drive one episode through :class:`PolicyAdapter`, timing every control step; the first chunk
    (a warm-up) is not counted. Returns per counted chunk (obs->chunk, per chunk) in ms."""
    bound = np.full(predictor.config.action_dim, np.inf, np.float32)
    adapter = PolicyAdapter(predictor, -bound, bound)
    adapter.reset(seed=0)
    step_ms = []
    for obs, privileged in observations:
        began = time.perf_counter()
        adapter.act(obs, privileged)
        step_ms.append((time.perf_counter() - began) * 1e3)
    chunk_steps = range(t_a, len(observations), t_a)  # steps 0, T_a, 2 T_a, ... predict
    return [step_ms[t] for t in chunk_steps], [sum(step_ms[t - t_a + 1 : t + 1]) for t in chunk_steps]


def _percentiles(values: list[float]) -> tuple[float, float]:
    return float(np.percentile(values, 50)), float(np.percentile(values, 99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["paper", "lerobot", "cpu-small", "state"])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--chunks", type=int, default=20, help="chunks timed per predictor (after one warm-up)")
    parser.add_argument("--denoise-steps", type=int, default=10)
    parser.add_argument("--device", default="cpu", help="torch device of the PyTorch rows (default: cpu)")
    args = parser.parse_args()
    device = torch.device(args.device)
    factories = [f for f in PREDICTORS if device.type == "cpu" or not f.cpu_only]
    if device.type == "cuda":
        factories.insert(3, PredictorFactory("torch cached, fp16", _half("fp16")))
    torch.set_num_threads(args.threads)
    load_before = os.getloadavg()
    print(f"device {device}, threads {args.threads}, DDIM {args.denoise_steps} steps, {args.chunks} chunks per predictor; "
          f"load average before: {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f}")
    results = []
    for preset in args.presets:
        torch.manual_seed(0)
        config = load_policy_config(preset, [f"params.num_inference_steps={args.denoise_steps}"])
        policy = make_policy(config, _stats(config)).to(device).eval()
        policy.requires_grad_(False)
        observations = _observations(config, 1 + args.chunks * config.n_action_steps)
        h, w = config.image_shape
        cameras = f"{len(config.cameras)} x {h}x{w}" if config.cameras else "none"
        print(f"{preset}: {policy.parameter_count() / 1e6:.1f} M parameters, cameras {cameras}")
        baseline: tuple[float, float] | None = None
        for factory in factories:
            last, total = _episode_ms(factory.build(policy), observations, config.n_action_steps)
            (last50, last99), (total50, total99) = _percentiles(last), _percentiles(total)
            baseline = baseline or (last50, total50)
            print(f"  {factory.name:28s} obs->chunk p50 {last50:9.1f} ms  p99 {last99:9.1f} ms  "
                  f"({baseline[0] / last50:5.1f}x)   per chunk p50 {total50:9.1f} ms  p99 {total99:9.1f} ms  ({baseline[1] / total50:5.1f}x)")
            results.append({
                "preset": preset, "predictor": factory.name, "chunks": len(last),
                "obs_to_chunk_ms_p50": round(last50, 2), "obs_to_chunk_ms_p99": round(last99, 2),
                "per_chunk_ms_p50": round(total50, 2), "per_chunk_ms_p99": round(total99, 2),
                "speedup_obs_to_chunk": round(baseline[0] / last50, 2),
                "speedup_per_chunk": round(baseline[1] / total50, 2),
            })
        del policy
    load_after = os.getloadavg()
    print(f"load average after: {load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f}")
    print(json.dumps({"device": str(device), "threads": args.threads, "denoise_steps": args.denoise_steps, "load_before": load_before,
                      "load_after": load_after, "results": results}))


if __name__ == "__main__":
    with torch.no_grad():
        main()
