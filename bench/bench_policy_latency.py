"""Parameter counts and inference latency of the policy presets (batch 1, one observation window).

Prints, per preset: parameters (all / image encoders / U-Net or transformer), the latency of one
``predict_chunk`` with DDIM at 10 steps against the 100-step baseline on the same weights, and for
the U-Net one denoising step in eager PyTorch against ONNX Runtime (fp32).

    .venv/bin/python bench/bench_policy_latency.py [--presets paper cpu-small state act] [--threads 1]
"""

from __future__ import annotations

import argparse
import io
import json
import statistics
import time

import torch

from doorpass.policy import DiffusionPolicy, load_policy_config, make_policy
from doorpass.policy.normalize import FeatureStats


def _stats(config) -> dict[str, FeatureStats]:
    dims = {"state": config.state_dim, "action": config.action_dim}
    if config.use_privileged:
        dims["privileged"] = config.privileged_dim
    return {k: FeatureStats(min=(-1.0,) * d, max=(1.0,) * d, mean=(0.0,) * d, std=(1.0,) * d) for k, d in dims.items()}


def _observation(config) -> dict[str, object]:
    obs: dict[str, object] = {"state": torch.zeros(1, config.n_obs_steps, config.state_dim)}
    if config.use_privileged:
        obs["privileged"] = torch.zeros(1, config.n_obs_steps, config.privileged_dim)
    if config.cameras:
        obs["images"] = {
            c: torch.randint(0, 256, (1, config.n_obs_steps, 3, *config.image_shape), dtype=torch.uint8)
            for c in config.cameras
        }
    return obs


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def _onnx_step_ms(policy: DiffusionPolicy, repeats: int, threads: int) -> float | None:
    try:
        import onnxruntime as ort
    except ImportError:
        return None
    c = policy.config
    sample = torch.randn(1, c.horizon, c.action_dim)
    k = torch.tensor([5])
    cond = torch.randn(1, c.n_obs_steps * policy.obs_dim)
    buffer = io.BytesIO()
    torch.onnx.export(policy.noise_net, (sample, k, cond), buffer, dynamo=False, opset_version=18,
                      input_names=["sample", "k", "cond"], output_names=["prediction"])
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    session = ort.InferenceSession(buffer.getvalue(), options, providers=["CPUExecutionProvider"])
    feeds = {"sample": sample.numpy(), "k": k.numpy(), "cond": cond.numpy()}
    with torch.no_grad():
        eager = policy.noise_net(sample, k, cond).numpy()
    difference = float(abs(session.run(None, feeds)[0] - eager).max())
    print(f"    onnx vs eager max |difference| {difference:.2e}")
    return _median_ms(lambda: session.run(None, feeds), repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    presets = ["paper", "shared-encoder", "cpu-small", "state", "act", "act-cpu-small"]
    parser.add_argument("--presets", nargs="+", default=presets)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--parameters-only", action="store_true", help="print parameter counts, skip timing")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    results = []
    for preset in args.presets:
        torch.manual_seed(0)
        config = load_policy_config(preset)
        policy = make_policy(config, _stats(config)).eval()
        obs = _observation(config)
        counts = policy.parameter_counts()
        encoders = counts.get("obs_encoder", 0) + counts.get("backbones", 0)
        row = {"preset": preset, "policy": policy.name, "parameters": counts["total"]}
        row["encoder_parameters"] = encoders
        print(f"{preset}: {row['parameters'] / 1e6:.2f} M parameters ({encoders / 1e6:.2f} M in image encoders)")
        results.append(row)
        if args.parameters_only:
            continue
        if isinstance(policy, DiffusionPolicy):
            for steps in (100, config.num_inference_steps):
                ms = _median_ms(lambda: policy.predict_chunk(obs, num_inference_steps=steps), args.repeats)
                row[f"predict_ms_ddim{steps}"] = round(ms, 2)
                print(f"  predict_chunk, DDIM {steps:3d} steps: {ms:8.1f} ms")
            print(f"  speed-up of {config.num_inference_steps} over 100 steps: "
                  f"{row['predict_ms_ddim100'] / row[f'predict_ms_ddim{config.num_inference_steps}']:.1f}x")
            sample = torch.randn(1, config.horizon, config.action_dim)
            cond = policy.encode_observations(obs)
            with torch.no_grad():
                eager = _median_ms(lambda: policy.noise_net(sample, torch.tensor([5]), cond), args.repeats * 4)
            onnx = _onnx_step_ms(policy, args.repeats * 4, args.threads)
            row.update(unet_step_ms_eager=round(eager, 3), unet_step_ms_onnx=None if onnx is None else round(onnx, 3))
            print(f"  one U-Net step: eager {eager:.2f} ms" + ("" if onnx is None else f", ONNX Runtime {onnx:.2f} ms"))
        else:
            ms = _median_ms(lambda: policy.predict_chunk(obs), args.repeats)
            row["predict_ms"] = round(ms, 2)
            print(f"  predict_chunk: {ms:8.1f} ms")
    print(json.dumps({"threads": args.threads, "results": results}))


if __name__ == "__main__":
    with torch.no_grad():
        main()
