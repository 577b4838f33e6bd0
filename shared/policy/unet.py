"""The denoising network: a 1D temporal U-Net over the action chunk, FiLM-conditioned on the
observation features and the denoising step.

Shapes: B batch, T_p horizon, D_a action size, C channels, D_c conditioning size.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class StepEmbedding(nn.Module):
    """(B,) denoising steps k -> (B, D) sinusoidal features, then a 2-layer MLP."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.Mish(), nn.Linear(4 * dim, dim))

    def forward(self, k: Tensor) -> Tensor:
        half = self.dim // 2
        frequencies = torch.exp(-math.log(10000.0) * torch.arange(half, device=k.device) / max(half - 1, 1))
        angles = k.float()[:, None] * frequencies[None]
        return self.mlp(torch.cat([angles.sin(), angles.cos()], dim=-1))


class ConvNormMish(nn.Sequential):
    """(B, C_in, T) -> (B, C_out, T): Conv1d ('same' padding), GroupNorm, Mish."""

    def __init__(self, channels_in: int, channels_out: int, kernel_size: int, n_groups: int) -> None:
        super().__init__(
            nn.Conv1d(channels_in, channels_out, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, channels_out),
            nn.Mish(),
        )


class FiLMResidualBlock(nn.Module):
    """(B, C_in, T), (B, D_c) -> (B, C_out, T): two conv blocks; between them the conditioning sets a
    per-channel gain (1 + scale, so a fresh block passes its input through) and shift (FiLM); a 1x1
    conv matches the residual when C_in != C_out."""

    def __init__(self, channels_in: int, channels_out: int, cond_dim: int, kernel_size: int, n_groups: int) -> None:
        super().__init__()
        self.first = ConvNormMish(channels_in, channels_out, kernel_size, n_groups)
        self.second = ConvNormMish(channels_out, channels_out, kernel_size, n_groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * channels_out))
        self.residual = nn.Conv1d(channels_in, channels_out, 1) if channels_in != channels_out else nn.Identity()

    def forward(self, x: Tensor, cond: Tensor) -> Tensor:
        return self.modulate(x, self.film(cond))

    def modulate(self, x: Tensor, film: Tensor) -> Tensor:
        """(B, C_in, T), (B, 2 C_out) FiLM output (gain, then shift) -> (B, C_out, T)."""
        h = self.first(x)
        scale, shift = film[:, :, None].chunk(2, dim=1)
        h = self.second((1 + scale) * h + shift)
        return h + self.residual(x)

    def step_film(self, step_embed: Tensor, obs_cond_dim: int) -> Tensor:
        """(B, D_k) step embedding -> (B, 2 C_out): the step's share of :attr:`film`, no bias.

        FiLM is Linear(Mish(cat(step, obs))); Mish acts elementwise, so Mish(cat(s, o)) =
        cat(Mish(s), Mish(o)), and a linear map of a concatenation is the sum of its maps of the
        two parts with the other zeroed: the step share plus :meth:`observation_film` is the
        whole FiLM output. Only affinity is used, so a LoRA-wrapped linear splits as exactly.
        """
        mish, linear = self.film
        cond = torch.cat([mish(step_embed), step_embed.new_zeros(step_embed.shape[0], obs_cond_dim)], dim=-1)
        return linear(cond) - linear(torch.zeros_like(cond))

    def observation_film(self, obs_cond: Tensor, step_embed_dim: int) -> Tensor:
        """(B, D_obs) observation features -> (B, 2 C_out): their share of :attr:`film`, bias
        included (see :meth:`step_film`)."""
        mish, linear = self.film
        return linear(torch.cat([obs_cond.new_zeros(obs_cond.shape[0], step_embed_dim), mish(obs_cond)], dim=-1))


class ConditionalUnet1D(nn.Module):
    """epsilon_theta(A^k, k, O): (B, T_p, D_a) noisy actions, (B,) steps, (B, D_obs) observation
    features -> (B, T_p, D_a) predicted noise (or clean chunk, by the policy's ``prediction_type``).

    Level i works at T_p / 2^i steps with ``down_dims[i]`` channels (so T_p must be divisible by
    2^(levels - 1)). The down path runs two FiLM blocks per level and halves T between levels; the
    up path doubles T back and, at every level, joins the down path's output there (skip
    connection) before two more FiLM blocks; a conv head maps level 0 back to D_a.
    """

    def __init__(
        self,
        action_dim: int,
        obs_cond_dim: int,
        down_dims: tuple[int, ...],
        step_embed_dim: int,
        kernel_size: int,
        n_groups: int,
    ) -> None:
        super().__init__()
        self.step_embedding = StepEmbedding(step_embed_dim)
        self.step_embed_dim = step_embed_dim
        self.obs_cond_dim = obs_cond_dim
        cond_dim = step_embed_dim + obs_cond_dim

        def block(c_in: int, c_out: int) -> FiLMResidualBlock:
            return FiLMResidualBlock(c_in, c_out, cond_dim, kernel_size, n_groups)

        widths = (action_dim, *down_dims)
        self.down = nn.ModuleList(
            nn.ModuleList([block(c_in, c_out), block(c_out, c_out)]) for c_in, c_out in zip(widths[:-1], widths[1:])
        )
        self.downsample = nn.ModuleList(nn.Conv1d(c, c, 3, stride=2, padding=1) for c in down_dims[:-1])
        self.middle = nn.ModuleList([block(down_dims[-1], down_dims[-1]), block(down_dims[-1], down_dims[-1])])
        # Up level i (from the coarsest but one to 0): upsample level i + 1, join level i's skip.
        self.upsample = nn.ModuleList(nn.ConvTranspose1d(c, c, 4, stride=2, padding=1) for c in down_dims[1:])
        self.up = nn.ModuleList(
            nn.ModuleList([block(c_coarse + c, c), block(c, c)]) for c, c_coarse in zip(down_dims[:-1], down_dims[1:])
        )
        self.head = nn.Sequential(
            ConvNormMish(down_dims[0], down_dims[0], kernel_size, n_groups), nn.Conv1d(down_dims[0], action_dim, 1)
        )

    def blocks(self) -> list[FiLMResidualBlock]:
        """The FiLM blocks in the order :meth:`forward_film` runs them: down, middle, up."""
        down = [block for level in self.down for block in level]
        up = [block for level in reversed(self.up) for block in level]
        return [*down, *self.middle, *up]

    def forward(self, noisy_actions: Tensor, k: Tensor, obs_cond: Tensor) -> Tensor:
        """The training path: FiLM on the concatenated step embedding and observation features."""
        cond = torch.cat([self.step_embedding(k), obs_cond], dim=-1)
        return self.forward_film(noisy_actions, [block.film(cond) for block in self.blocks()])

    def step_film(self, k: Tensor) -> list[Tensor]:
        """(B,) steps -> per block (:meth:`blocks`) the (B, 2 C) step share of its FiLM output:
        fixed per k, so inference computes it once per DDIM step at load time."""
        embed = self.step_embedding(k)
        return [block.step_film(embed, self.obs_cond_dim) for block in self.blocks()]

    def observation_film(self, obs_cond: Tensor) -> list[Tensor]:
        """(B, D_obs) -> per block the (B, 2 C) observation share of its FiLM output (bias
        included): fixed over a chunk's denoising, so inference computes it once per chunk. The
        sum of both shares is exactly what :meth:`forward` computes, up to float rounding."""
        return [block.observation_film(obs_cond, self.step_embed_dim) for block in self.blocks()]

    def forward_film(self, noisy_actions: Tensor, film: list[Tensor]) -> Tensor:
        """(B, T_p, D_a) noisy actions and every block's (B, 2 C) FiLM output, in :meth:`blocks`
        order -> (B, T_p, D_a) prediction."""
        films = iter(film)
        x = noisy_actions.transpose(1, 2)  # (B, D_a, T_p)
        skips = []
        for level, (first, second) in enumerate(self.down):
            x = second.modulate(first.modulate(x, next(films)), next(films))
            if level < len(self.downsample):
                skips.append(x)
                x = self.downsample[level](x)
        for module in self.middle:
            x = module.modulate(x, next(films))
        for level in reversed(range(len(self.up))):
            first, second = self.up[level]
            x = torch.cat([self.upsample[level](x), skips.pop()], dim=1)
            x = second.modulate(first.modulate(x, next(films)), next(films))
        return self.head(x).transpose(1, 2)
