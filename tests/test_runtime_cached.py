"""The feature-cache predictor: the same chunks as the plain model, each frame encoded at most once
(only those a window holds), and the U-Net's split FiLM equal to the plain one over a DDIM loop."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from doorpass.errors import ConfigError
from doorpass.policy import make_policy
from doorpass.policy.encoders import CameraEncoder
from doorpass.policy.lora import LoraSettings, add_lora
from doorpass.runtime import CachedTorchPredictor, PolicyAdapter, TorchPredictor
from doorpass.runtime.cached import PolicyKindError
from policy_inputs import random_batch, random_observations, random_stats, tiny

torch.set_num_threads(1)

EPISODE_STEPS = 11
"""Long enough that the T_o window slides past the padded start (T_o = 3)."""
CHUNK_TOLERANCE = 3e-5
"""Float32 rounding (a frame encoded alone or in a batch, FiLM summed from two halves: ~1e-7 per
U-Net block) grows through 10 denoising steps of these tiny random nets; the plain model's own
chunks differ by up to 2.4e-5 between batch sizes 1 and 2 here. One step is compared at 1e-5."""


def _config(kind: str):
    if kind == "state-relative":
        return replace(tiny("state"), relative_positions=True)
    return tiny(kind)


def _policy(config, seed: int = 0):
    torch.manual_seed(seed)
    return make_policy(config, random_stats(config, seed)).eval()


def _observations(config, seed: int) -> list[dict[str, object]]:
    """An episode of EPISODE_STEPS observations."""
    return random_observations(config, EPISODE_STEPS, seed)


@pytest.mark.parametrize("kind", ["diffusion", "state", "state-relative"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cached_chunks_equal_the_plain_models_over_an_episode(kind, seed):
    config = _config(kind)
    policy = _policy(config, seed)
    plain, cached = TorchPredictor(policy), CachedTorchPredictor(policy)
    for episode in range(2):  # the second episode checks that reset forgets the first
        plain.reset()
        cached.reset()
        for t, obs in enumerate(_observations(config, 10 * seed + episode)):
            plain.observe(obs)
            cached.observe(obs)
            expected = plain.predict(torch.Generator().manual_seed(seed * 100 + t))
            chunk = cached.predict(torch.Generator().manual_seed(seed * 100 + t))
            assert chunk.shape == (config.horizon, 17) and chunk.dtype == np.float32
            np.testing.assert_allclose(chunk, expected, rtol=1e-5, atol=CHUNK_TOLERANCE)


def _recording_frames(policy) -> list[torch.Tensor]:
    """Every (3, H, W) frame a camera encoder of ``policy`` encodes from now on, in order."""
    seen: list[torch.Tensor] = []
    for module in policy.modules():
        if isinstance(module, CameraEncoder):
            module.register_forward_hook(lambda _module, inputs, _output: seen.extend(inputs[0].unbind(0)))
    return seen


def _same_frames(seen: list[torch.Tensor], expected: list[torch.Tensor]) -> bool:
    return len(seen) == len(expected) and all(torch.equal(a, b) for a, b in zip(seen, expected))


def test_a_chunk_every_step_encodes_each_frame_exactly_once():
    config = tiny("diffusion")
    policy = _policy(config)
    seen = _recording_frames(policy)
    cached = CachedTorchPredictor(policy)
    observations = _observations(config, 0)
    for t, obs in enumerate(observations):
        cached.observe(obs)
        cached.predict(torch.Generator().manual_seed(t))
    assert _same_frames(seen, [obs["images"][c] for obs in observations for c in config.cameras])
    seen.clear()
    plain = TorchPredictor(policy)  # for contrast: the plain model encodes the whole window per chunk
    for obs in observations[:2]:
        plain.observe(obs)
        plain.predict()
    assert len(seen) == 2 * config.n_obs_steps * len(config.cameras)


def test_the_adapter_has_only_window_frames_encoded_once_each_as_they_arrive():
    """T_a = 8 > T_o = 3: a chunk at steps 0, 8, 16 holds steps 0 | 6, 7, 8 | 14, 15, 16; the steps
    between are never encoded, and steps 6 and 7 are encoded at their own step, before the chunk."""
    config = tiny("diffusion")
    policy = _policy(config)
    seen = _recording_frames(policy)
    adapter = PolicyAdapter(CachedTorchPredictor(policy), np.full(17, -1.0), np.full(17, 1.0))
    adapter.reset(seed=0)
    observations = _observations(config, 1)[:9]
    for t, obs in enumerate(observations):
        frames = {c: obs["images"][c].permute(1, 2, 0).numpy() for c in config.cameras}
        adapter.act(frames | {"state": obs["state"].numpy()}, obs["privileged"] if config.use_privileged else None)
        encoded_steps = {0: [0], 6: [0, 6], 7: [0, 6, 7], 8: [0, 6, 7, 8]}.get(t)
        if encoded_steps is not None:
            expected = [observations[i]["images"][c] for i in encoded_steps for c in config.cameras]
            assert _same_frames(seen, expected), f"step {t}"
    assert len(adapter.chunk_seconds) == 2


@pytest.mark.parametrize("with_lora", [False, True])
def test_split_film_equals_the_plain_unet_over_a_full_ddim_loop(with_lora):
    config = tiny("diffusion")
    policy = _policy(config)
    if with_lora:  # LoRA-wrapped FiLM layers (adapters not yet merged) split exactly too
        add_lora(policy, LoraSettings(rank=2))
        with torch.no_grad():
            for name, parameter in policy.named_parameters():
                if "lora_B" in name:
                    parameter.normal_(std=0.1)
        policy.eval()
    net = policy.noise_net
    batch = random_batch(config, batch_size=1, seed=3)
    with torch.no_grad():
        cond = policy.encode_observations(batch)
        noise = torch.randn(1, config.horizon, 17, generator=torch.Generator().manual_seed(4))
        steps = policy.schedule.ddim_steps(config.num_inference_steps)
        observation_film = net.observation_film(cond)
        step_film = {k: net.step_film(torch.tensor([k])) for k in steps}
        for k in steps:  # each denoising step alone
            sample = torch.randn(1, config.horizon, 17, generator=torch.Generator().manual_seed(k))
            split = net.forward_film(sample, [s + o for s, o in zip(step_film[k], observation_film)])
            torch.testing.assert_close(split, net(sample, torch.tensor([k]), cond), rtol=1e-5, atol=1e-5)
        plain = policy.denoise(noise, lambda x, k: net(x, torch.tensor([k]), cond))
        split = policy.denoise(
            noise, lambda x, k: net.forward_film(x, [s + o for s, o in zip(step_film[k], observation_film)])
        )
    torch.testing.assert_close(split, plain, rtol=1e-5, atol=CHUNK_TOLERANCE)
    assert not torch.equal(plain, noise)


def test_only_diffusion_policies_are_cached():
    with pytest.raises(PolicyKindError, match="runs diffusion policies, not 'act'"):
        CachedTorchPredictor(_policy(tiny("act-state")))


def test_a_step_encoded_alone_equals_its_place_in_the_plain_window():
    config = tiny("diffusion")
    policy = _policy(config)
    plain, cached = TorchPredictor(policy), CachedTorchPredictor(policy)
    for obs in _observations(config, 5)[:4]:
        plain.observe(obs)
        cached.observe(obs)
    with torch.no_grad():
        window = policy.encode_observations(plain.history_batch())
    torch.testing.assert_close(cached.conditioning(), window, rtol=1e-5, atol=1e-6)


def test_an_episode_through_the_adapter_acts_as_the_plain_model_does():
    config = tiny("diffusion")
    policy = _policy(config)
    bounds = np.full(17, -1e6), np.full(17, 1e6)
    plain, cached = PolicyAdapter(TorchPredictor(policy), *bounds), PolicyAdapter(CachedTorchPredictor(policy), *bounds)
    plain.reset(seed=3)
    cached.reset(seed=3)
    for obs in _observations(config, 2):
        environment = {c: obs["images"][c].permute(1, 2, 0).numpy() for c in config.cameras}
        environment["state"] = obs["state"].numpy()
        np.testing.assert_allclose(cached.act(environment), plain.act(environment), rtol=1e-5, atol=CHUNK_TOLERANCE)
    assert len(cached.chunk_seconds) == len(plain.chunk_seconds) == 2


@pytest.mark.parametrize("precision", ["bf16", "fp16"])
@pytest.mark.parametrize("kind", ["diffusion", "state"])
def test_half_precision_casts_the_networks_and_keeps_the_normalization(kind, precision):
    """(How near their chunks stay: tests/test_runtime_export.py, on fitted policies.)"""
    config = _config(kind)
    reference, half = CachedTorchPredictor(_policy(config)), CachedTorchPredictor(_policy(config), precision)
    dtype = {"bf16": torch.bfloat16, "fp16": torch.float16}[precision]
    assert {p.dtype for p in half.policy.noise_net.parameters()} == {dtype}
    if config.cameras:
        assert {p.dtype for p in half.policy.obs_encoder.parameters()} == {dtype}
    assert half.policy.normalizer.action_scale.dtype == torch.float32
    for t, obs in enumerate(_observations(config, seed=5)[:4]):
        reference.observe(obs)
        half.observe(obs)
        expected = reference.predict(torch.Generator().manual_seed(t))
        chunk = half.predict(torch.Generator().manual_seed(t))
        assert chunk.dtype == np.float32 and chunk.shape == expected.shape
        assert np.isfinite(chunk).all() and not np.array_equal(chunk, expected)


def test_an_unknown_precision_or_a_capture_off_cuda_is_refused():
    with pytest.raises(ConfigError, match=r"unknown precision 'int4' \(known: fp32, bf16, fp16\)"):
        CachedTorchPredictor(_policy(tiny("state")), "int4")
    with pytest.raises(ConfigError, match="capture needs a CUDA device; the policy is on 'cpu'"):
        CachedTorchPredictor(_policy(tiny("state")), "bf16", capture=True)
    assert not CachedTorchPredictor(_policy(tiny("state"))).capture  # the CPU default


@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need a CUDA GPU")
@pytest.mark.parametrize("precision", ["fp32", "bf16", "fp16"])
def test_a_captured_cuda_graph_gives_the_eager_chunks(precision):
    config = tiny("diffusion")
    captured = CachedTorchPredictor(_policy(config).cuda(), precision)
    eager = CachedTorchPredictor(_policy(config).cuda(), precision, capture=False)
    assert captured.capture
    for t, obs in enumerate(_observations(config, seed=6)):
        captured.observe(obs)
        eager.observe(obs)
        expected = eager.predict(torch.Generator().manual_seed(t))
        np.testing.assert_allclose(captured.predict(torch.Generator().manual_seed(t)), expected, rtol=0, atol=1e-6)
