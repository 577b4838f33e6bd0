"""ACT (Zhao et al. 2023), the paper's baseline: a conditional VAE over action chunks with a
transformer encoder-decoder, and temporal ensembling of overlapping chunks at inference.

Training encodes the expert chunk (with the state) into a latent z (the CVAE encoder); the policy
decodes z, the state and the camera feature maps into a chunk of T_p actions. At inference z = 0.
d below is ``dim_model``; ACT sees the current observation only (T_o = 1).
"""

from __future__ import annotations

import math
from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from doorpass.policy.base import Batch, Policy
from doorpass.policy.config import ACTConfig
from doorpass.policy.encoders import ImageBackbone
from doorpass.policy.normalize import DatasetStats


def sinusoid_1d(length: int, dim: int) -> Tensor:
    """(length, dim) fixed sinusoidal position features."""
    position = torch.arange(length, dtype=torch.float32)[:, None]
    frequency = torch.exp(-math.log(10000.0) * torch.arange(0, dim, 2, dtype=torch.float32) / dim)
    table = torch.zeros(length, dim)
    table[:, 0::2] = torch.sin(position * frequency)
    table[:, 1::2] = torch.cos(position * frequency[: dim // 2])
    return table


def sinusoid_2d(height: int, width: int, dim: int) -> Tensor:
    """(height * width, dim) position features of a feature map: half the channels encode the row,
    half the column."""
    rows = sinusoid_1d(height, dim // 2)[:, None, :].expand(height, width, dim // 2)
    cols = sinusoid_1d(width, dim - dim // 2)[None, :, :].expand(height, width, dim - dim // 2)
    return torch.cat([rows, cols], dim=-1).reshape(height * width, dim)


def _feed_forward(config: ACTConfig) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(config.dim_model, config.dim_feedforward),
        nn.ReLU(),
        nn.Dropout(config.dropout),
        nn.Linear(config.dim_feedforward, config.dim_model),
    )


class Attention(nn.Module):
    """Multi-head scaled dot-product attention with its four projections as plain ``nn.Linear``
    layers, so LoRA adapters reach them (``nn.MultiheadAttention`` reads its weights directly).

    ``forward(query (B, Lq, d), key (B, Lk, d), value (B, Lk, d), padding (B, Lk) bool, True =
    ignore) -> (B, Lq, d)``.
    """

    def __init__(self, dim: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.heads = heads
        self.dropout = dropout
        self.q_proj, self.k_proj, self.v_proj, self.out_proj = (nn.Linear(dim, dim) for _ in range(4))

    def forward(self, query: Tensor, key: Tensor, value: Tensor, padding: Tensor | None = None) -> Tensor:
        b, lq, d = query.shape

        def heads(x: Tensor) -> Tensor:  # (B, L, d) -> (B, heads, L, d / heads)
            return x.view(b, x.shape[1], self.heads, d // self.heads).transpose(1, 2)

        mask = None if padding is None else ~padding[:, None, None, :]  # True = attend
        attended = F.scaled_dot_product_attention(
            heads(self.q_proj(query)),
            heads(self.k_proj(key)),
            heads(self.v_proj(value)),
            attn_mask=mask,
            dropout_p=self.dropout if self.training else 0.0,
        )
        return self.out_proj(attended.transpose(1, 2).reshape(b, lq, d))


class EncoderBlock(nn.Module):
    """(B, L, d) -> (B, L, d): self-attention and a ReLU feed-forward, each residual then LayerNorm
    (ACT's post-norm)."""

    def __init__(self, config: ACTConfig) -> None:
        super().__init__()
        d = config.dim_model
        self.attention = Attention(d, config.n_heads, config.dropout)
        self.feed_forward = _feed_forward(config)
        self.norm_attention = nn.LayerNorm(d)
        self.norm_feed_forward = nn.LayerNorm(d)
        self.dropout = nn.Dropout(config.dropout)

    def forward(self, x: Tensor, padding: Tensor | None = None) -> Tensor:
        attended = self.attention(x, x, x, padding)
        x = self.norm_attention(x + self.dropout(attended))
        return self.norm_feed_forward(x + self.dropout(self.feed_forward(x)))


class DecoderBlock(nn.Module):
    """(B, T_p, d) queries, (B, L, d) memory -> (B, T_p, d): self-attention, cross-attention to the
    memory, feed-forward; each residual then LayerNorm."""

    def __init__(self, config: ACTConfig) -> None:
        super().__init__()
        d = config.dim_model
        self.attention = Attention(d, config.n_heads, config.dropout)
        self.cross_attention = Attention(d, config.n_heads, config.dropout)
        self.feed_forward = _feed_forward(config)
        self.norm_attention = nn.LayerNorm(d)
        self.norm_cross_attention = nn.LayerNorm(d)
        self.norm_feed_forward = nn.LayerNorm(d)
        self.dropout = nn.Dropout(config.dropout)

    def forward(self, x: Tensor, memory: Tensor) -> Tensor:
        attended = self.attention(x, x, x)
        x = self.norm_attention(x + self.dropout(attended))
        attended = self.cross_attention(x, memory, memory)
        x = self.norm_cross_attention(x + self.dropout(attended))
        return self.norm_feed_forward(x + self.dropout(self.feed_forward(x)))


class ACTPolicy(Policy):
    """ACT behind the common interface. Temporal ensembling (``temporal_ensemble_coeff``) happens at
    inference, in :class:`doorpass.runtime.PolicyAdapter`: a chunk every step, overlapping ones averaged."""

    config_class: ClassVar[type[ACTConfig]] = ACTConfig
    lora_scopes: ClassVar[tuple[str, ...]] = ("backbones", "encoder", "decoder", "vae_encoder")
    config: ACTConfig

    def __init__(self, config: ACTConfig, stats: DatasetStats) -> None:
        super().__init__(config, stats)
        d = config.dim_model
        proprio_dim = config.state_dim + config.privileged_dim
        # CVAE encoder: [CLS, state, a_0 .. a_{T_p-1}] -> (mu, log var) of z.
        self.vae_cls = nn.Parameter(torch.zeros(1, 1, d))
        self.vae_state_in = nn.Linear(proprio_dim, d)
        self.vae_action_in = nn.Linear(config.action_dim, d)
        self.register_buffer("vae_position", sinusoid_1d(2 + config.horizon, d)[None], persistent=False)
        self.vae_encoder = nn.ModuleList(EncoderBlock(config) for _ in range(config.n_vae_encoder_layers))
        self.latent_out = nn.Linear(d, 2 * config.latent_dim)
        # Policy: [z, state, image tokens...] -> memory; T_p queries -> actions.
        self.latent_in = nn.Linear(config.latent_dim, d)
        self.state_in = nn.Linear(proprio_dim, d)
        self.token_position = nn.Parameter(torch.zeros(1, 2, d))
        if config.cameras:
            shared = config.encoder.share_across_cameras
            names = ("shared",) if shared else config.cameras
            self.backbones = nn.ModuleDict({name: ImageBackbone(config.encoder) for name in names})
            channels, height, width = next(iter(self.backbones.values())).output_shape(config.image_shape)
            self.image_in = nn.Conv2d(channels, d, kernel_size=1)
            self.camera_embedding = nn.Parameter(torch.zeros(len(config.cameras), 1, d))
            self.register_buffer("image_position", sinusoid_2d(height, width, d)[None], persistent=False)
        self.encoder = nn.ModuleList(EncoderBlock(config) for _ in range(config.n_encoder_layers))
        self.decoder = nn.ModuleList(DecoderBlock(config) for _ in range(config.n_decoder_layers))
        self.queries = nn.Parameter(torch.randn(1, config.horizon, d) * 0.02)
        self.action_out = nn.Linear(d, config.action_dim)

    def _proprioception(self, obs: Batch) -> Tensor:
        """(B, D_s [+ D_p]) normalized current state."""
        parts = [self.normalizer.normalize("state", obs["state"][:, -1])]
        if self.config.use_privileged:
            parts.append(self.normalizer.normalize("privileged", obs["privileged"][:, -1]))
        return torch.cat(parts, dim=-1)

    def _image_tokens(self, obs: Batch) -> Tensor:
        """(B, n_cameras * h' * w', d) camera feature-map tokens with position and camera embeddings."""
        tokens = []
        for i, camera in enumerate(self.config.cameras):
            backbone = self.backbones["shared" if self.config.encoder.share_across_cameras else camera]
            maps = self.image_in(backbone(obs["images"][camera][:, -1]))  # (B, d, h', w')
            tokens.append(maps.flatten(2).transpose(1, 2) + self.image_position + self.camera_embedding[i])
        return torch.cat(tokens, dim=1)

    def _latent(self, proprio: Tensor, actions: Tensor, action_is_pad: Tensor | None) -> tuple[Tensor, Tensor]:
        """(mu, log var), each (B, latent_dim), of z given the normalized expert chunk (B, T_p, D_a)."""
        b = proprio.shape[0]
        tokens = torch.cat(
            [self.vae_cls.expand(b, -1, -1), self.vae_state_in(proprio)[:, None], self.vae_action_in(actions)], dim=1
        )
        padding = None
        if action_is_pad is not None:
            padding = torch.cat([torch.zeros(b, 2, dtype=torch.bool, device=proprio.device), action_is_pad], dim=1)
        x = tokens + self.vae_position
        for block in self.vae_encoder:
            x = block(x, padding)
        mu, log_var = self.latent_out(x[:, 0]).chunk(2, dim=-1)
        return mu, log_var

    def _decode(self, obs: Batch, proprio: Tensor, z: Tensor) -> Tensor:
        """(B, T_p, D_a) normalized actions from the observation and latent z."""
        b = proprio.shape[0]
        tokens = torch.stack([self.latent_in(z), self.state_in(proprio)], dim=1) + self.token_position
        if self.config.cameras:
            tokens = torch.cat([tokens, self._image_tokens(obs)], dim=1)
        memory = tokens
        for block in self.encoder:
            memory = block(memory)
        x = self.queries.expand(b, -1, -1)
        for block in self.decoder:
            x = block(x, memory)
        return self.action_out(x)

    def compute_loss(self, batch: Batch) -> Tensor:
        """L1 over unpadded actions (normalized) + ``kl_weight`` * KL(q(z | chunk, state) || N(0, I))."""
        self.check_batch(batch, with_action=True)
        proprio = self._proprioception(batch)
        target = self.normalize_action(batch["action"], batch["state"])
        is_pad = batch.get("action_is_pad")
        mu, log_var = self._latent(proprio, target, is_pad)
        z = mu + (0.5 * log_var).exp() * torch.randn_like(mu)
        error = (self._decode(batch, proprio, z) - target).abs()
        if is_pad is not None:
            keep = (~is_pad).unsqueeze(-1).to(error.dtype)
            l1 = (error * keep).sum() / (keep.sum() * error.shape[-1]).clamp(min=1)
        else:
            l1 = error.mean()
        kl = (-0.5 * (1 + log_var - mu.pow(2) - log_var.exp())).sum(-1).mean()
        return l1 + self.config.kl_weight * kl

    @torch.no_grad()
    def predict_chunk(self, obs: Batch, generator: torch.Generator | None = None) -> Tensor:
        """(B, T_p, D_a) actions in real units with z = 0 (deterministic; ``generator`` is unused)."""
        b = self.check_batch(obs, with_action=False)
        proprio = self._proprioception(obs)
        z = torch.zeros(b, self.config.latent_dim, device=proprio.device, dtype=proprio.dtype)
        return self.unnormalize_action(self._decode(obs, proprio, z), obs["state"])
