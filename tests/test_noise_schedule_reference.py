"""The noise schedule and the DDIM update against diffusers' DDPMScheduler and DDIMScheduler.

diffusion_policy (which the paper builds on) trains and samples with these two classes
(squaredcos_cap_v2 betas, clipping, "leading" timestep spacing, alpha at the clean end = 1); the
project's own code must agree with them to 1e-6.
"""

from __future__ import annotations

import pytest
import torch

from doorpass.policy.noise_schedule import NoiseSchedule

diffusers = pytest.importorskip("diffusers", reason="diffusers is a test dependency (pip install -e '.[test]')")

K = 100


def reference(kind: str, prediction_type: str, clip: bool):
    common = dict(
        num_train_timesteps=K,
        beta_schedule="squaredcos_cap_v2",
        clip_sample=clip,
        prediction_type=prediction_type,
    )
    if kind == "ddpm":
        return diffusers.DDPMScheduler(**common)
    return diffusers.DDIMScheduler(**common, set_alpha_to_one=True, steps_offset=0)


def test_forward_noising_matches_ddpm():
    ours = NoiseSchedule(K, "cosine")
    theirs = reference("ddpm", "epsilon", True)
    assert torch.allclose(ours.alpha_bar.double(), theirs.alphas_cumprod.double(), atol=1e-6)
    g = torch.Generator().manual_seed(0)
    clean, noise = torch.randn(4, 16, 17, generator=g), torch.randn(4, 16, 17, generator=g)
    k = torch.tensor([0, 17, 63, 99])
    assert torch.allclose(ours.add_noise(clean, noise, k), theirs.add_noise(clean, noise, k), atol=1e-6)


@pytest.mark.parametrize("prediction_type", ["epsilon", "sample"])
@pytest.mark.parametrize("clip", [True, False])
@pytest.mark.parametrize("steps", [100, 30, 20, 10])
def test_ddim_sampling_matches_ddim(prediction_type, clip, steps):
    """The same made-up model, sampled by both from the same noise: equal at every step."""
    ours = NoiseSchedule(K, "cosine")
    theirs = reference("ddim", prediction_type, clip)
    theirs.set_timesteps(steps)
    assert ours.ddim_steps(steps) == theirs.timesteps.tolist()
    weights = torch.randn(17, 17, generator=torch.Generator().manual_seed(1)) * 0.7

    def model(sample: torch.Tensor, k: int) -> torch.Tensor:  # large enough that clipping acts
        return torch.tanh(sample @ weights) * (1.5 + k / K)

    start = torch.randn(2, 16, 17, generator=torch.Generator().manual_seed(2))
    a = b = start
    schedule = ours.ddim_steps(steps)
    for k, k_prev in zip(schedule, schedule[1:] + [-1]):
        a = ours.ddim_step(a, model(a, k), k, k_prev, prediction_type, clip)
        b = theirs.step(model(b, k), k, b).prev_sample
        assert torch.allclose(a, b, atol=1e-6), f"step {k}: max difference {float((a - b).abs().max())}"
