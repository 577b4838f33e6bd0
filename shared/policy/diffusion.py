"""The paper's diffusion policy: p(A_t | O_t) by denoising an action chunk conditioned on observations.

O_t: the last T_o observations, each o = [z_cam1, z_cam2, z_cam3, state (, privileged)] with z from
one image encoder per camera. Training: the U-Net predicts the noise added to a DDPM-noised
normalized chunk (the paper; ``prediction_type: sample`` predicts the clean chunk instead), k drawn
uniformly from the K-step schedule. Inference: DDIM from Gaussian noise in ``num_inference_steps``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor

from doorpass.policy.base import Batch, Policy
from doorpass.policy.config import DiffusionConfig
from doorpass.policy.encoders import ObservationEncoder
from doorpass.policy.noise_schedule import NoiseSchedule
from doorpass.policy.normalize import DatasetStats
from doorpass.policy.unet import ConditionalUnet1D


class DiffusionPolicy(Policy):
    """Image (or state-only) diffusion policy with a FiLM 1D U-Net; see :mod:`doorpass.policy.base`."""

    config_class: ClassVar[type[DiffusionConfig]] = DiffusionConfig
    lora_scopes: ClassVar[tuple[str, ...]] = ("noise_net", "obs_encoder")
    config: DiffusionConfig

    def __init__(self, config: DiffusionConfig, stats: DatasetStats) -> None:
        super().__init__(config, stats)
        self.obs_encoder = (
            ObservationEncoder(config.encoder, config.cameras, config.image_shape) if config.cameras else None
        )
        image_dim = self.obs_encoder.feature_dim if self.obs_encoder is not None else 0
        self.obs_dim = image_dim + config.state_dim + config.privileged_dim
        """d_o: features of one observation step."""
        self.noise_net = ConditionalUnet1D(
            action_dim=config.action_dim,
            obs_cond_dim=config.n_obs_steps * self.obs_dim,
            down_dims=config.down_dims,
            step_embed_dim=config.diffusion_step_embed_dim,
            kernel_size=config.kernel_size,
            n_groups=config.n_groups,
        )
        self.schedule = NoiseSchedule(config.num_train_timesteps, config.beta_schedule)

    def encode_observations(self, obs: Batch) -> Tensor:
        """Observation batch -> (B, T_o * d_o) conditioning: per step image features then normalized state."""
        parts = []
        if self.obs_encoder is not None:
            parts.append(self.obs_encoder(obs["images"]))
        parts.append(self.normalizer.normalize("state", obs["state"]))
        if self.config.use_privileged:
            parts.append(self.normalizer.normalize("privileged", obs["privileged"]))
        return torch.cat(parts, dim=-1).flatten(1)

    def compute_loss(self, batch: Batch) -> Tensor:
        """MSE between the drawn noise (or, for ``prediction_type: sample``, the clean chunk) and the
        U-Net's prediction, over the chunk (unpadded steps only when ``mask_padded_actions``)."""
        b = self.check_batch(batch, with_action=True)
        cond = self.encode_observations(batch)
        clean = self.normalize_action(batch["action"], batch["state"])
        noise = torch.randn_like(clean)
        k = torch.randint(0, self.schedule.num_steps, (b,), device=clean.device)
        prediction = self.noise_net(self.schedule.add_noise(clean, noise, k), k, cond)
        target = noise if self.config.prediction_type == "epsilon" else clean
        error = F.mse_loss(prediction, target, reduction="none")
        if self.config.mask_padded_actions and "action_is_pad" in batch:
            keep = (~batch["action_is_pad"]).unsqueeze(-1).to(error.dtype)
            return (error * keep).sum() / (keep.sum() * error.shape[-1]).clamp(min=1)
        return error.mean()

    @torch.no_grad()
    def predict_chunk(
        self, obs: Batch, generator: torch.Generator | None = None, num_inference_steps: int | None = None
    ) -> Tensor:
        """(B, T_p, D_a) actions, real units; ``num_inference_steps`` overrides the config's DDIM steps
        (for comparisons on the same weights)."""
        b = self.check_batch(obs, with_action=False)
        cond = self.encode_observations(obs)
        c = self.config
        # Drawn where the generator lives (a CPU generator may drive a policy on a GPU).
        noise_device = generator.device if generator is not None else cond.device
        noise = torch.randn((b, c.horizon, c.action_dim), generator=generator, device=noise_device)

        def estimate(sample: Tensor, k: int) -> Tensor:
            return self.noise_net(sample, torch.full((b,), k, device=cond.device, dtype=torch.long), cond)

        chunk = self.denoise(noise.to(cond.device, cond.dtype), estimate, num_inference_steps)
        return self.unnormalize_action(chunk, obs["state"])

    def denoise(
        self, noise: Tensor, estimate: Callable[[Tensor, int], Tensor], num_inference_steps: int | None = None
    ) -> Tensor:
        """DDIM (eta = 0) from ``noise`` (B, T_p, D_a) to a normalized (B, T_p, D_a) chunk.

        ``estimate(sample, k)`` is the U-Net's output at step k for the chunk's conditioning (the
        plain :meth:`ConditionalUnet1D.forward` here; the runtime's FiLM-split path in
        :class:`doorpass.runtime.CachedTorchPredictor`); ``num_inference_steps`` as in
        :meth:`predict_chunk`.
        """
        c = self.config
        steps = self.schedule.ddim_steps(num_inference_steps or c.num_inference_steps)
        sample = noise
        for k, k_prev in zip(steps, steps[1:] + [-1]):
            sample = self.schedule.ddim_step(sample, estimate(sample, k), k, k_prev, c.prediction_type, c.clip_sample)
        return sample
