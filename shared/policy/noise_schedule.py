"""The diffusion noise schedule: DDPM forward noising for training, DDIM denoising for inference.

Both use the same K-step schedule (cumulative signal fractions alpha_bar_k, k = 0..K-1), so a model
trained with K = 100 steps can be sampled with any number of DDIM steps <= K.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from doorpass.errors import ConfigError

_MAX_BETA = 0.999


def cosine_betas(num_steps: int, offset: float = 0.008) -> Tensor:
    """(K,) betas of the squared-cosine schedule: alpha_bar(t) = cos^2((t + s) / (1 + s) * pi / 2)."""

    def alpha_bar(t: float) -> float:
        return math.cos((t + offset) / (1 + offset) * math.pi / 2) ** 2

    return torch.tensor(
        [min(1 - alpha_bar((k + 1) / num_steps) / alpha_bar(k / num_steps), _MAX_BETA) for k in range(num_steps)],
        dtype=torch.float64,
    )


def linear_betas(num_steps: int, start: float = 1e-4, end: float = 0.02) -> Tensor:
    """(K,) betas rising linearly (Ho et al.)."""
    return torch.linspace(start, end, num_steps, dtype=torch.float64)


class NoiseSchedule(nn.Module):
    """alpha_bar_k of a K-step schedule (a non-persistent buffer, so it follows ``.to(device)``)."""

    def __init__(self, num_steps: int, kind: str) -> None:
        super().__init__()
        betas = cosine_betas(num_steps) if kind == "cosine" else linear_betas(num_steps)
        self.num_steps = num_steps
        # float32 throughout, as diffusers' schedulers compute it: samplers agree to rounding.
        self.register_buffer("alpha_bar", torch.cumprod(1 - betas.float(), 0), persistent=False)

    def add_noise(self, clean: Tensor, noise: Tensor, k: Tensor) -> Tensor:
        """A^k = sqrt(alpha_bar_k) A^0 + sqrt(1 - alpha_bar_k) eps; (B, T, D) tensors, (B,) steps."""
        a = self.alpha_bar[k].view(-1, 1, 1)
        return a.sqrt() * clean + (1 - a).sqrt() * noise

    def ddim_steps(self, count: int) -> list[int]:
        """``count`` steps ``K // count`` apart from step 0, in denoising (descending) order (K = 100,
        count = 10: 90, 80, ..., 0; count = 30: 87, 84, ..., 0): diffusers' "leading" spacing, which
        diffusion_policy's DDIM sampling used. It skips the last steps of the cosine schedule, where
        alpha_bar is nearly 0 and the predicted clean chunk is ill-conditioned."""
        if not 1 <= count <= self.num_steps:
            raise ConfigError(f"DDIM steps must be in [1, K = {self.num_steps}], got {count}")
        return [i * (self.num_steps // count) for i in reversed(range(count))]

    def ddim_step(self, sample: Tensor, prediction: Tensor, k: int, k_prev: int, predicts: str, clip: bool) -> Tensor:
        """One deterministic DDIM update (eta = 0) from step ``k`` to ``k_prev`` (-1: the clean end).

        ``prediction`` is the model's estimate of the noise (``predicts="epsilon"``) or of the clean
        sample (``"sample"``). The clean estimate is clipped to [-1, 1] when ``clip`` (normalized
        actions live there); the noise estimate is taken before clipping, as diffusers'
        ``DDIMScheduler.step`` does by default (``use_clipped_model_output=False``), which
        diffusion_policy samples with.
        """
        a = self.alpha_bar[k]
        a_prev = self.alpha_bar[k_prev] if k_prev >= 0 else torch.ones_like(a)
        if predicts == "epsilon":
            noise = prediction
            clean = (sample - (1 - a).sqrt() * prediction) / a.sqrt()
        else:
            clean = prediction
            noise = (sample - a.sqrt() * clean) / (1 - a).sqrt()
        if clip:
            clean = clean.clamp(-1, 1)
        return a_prev.sqrt() * clean + (1 - a_prev).sqrt() * noise
