"""The one interface every policy implements, so the trainer, evaluator and gateway never branch on it.

Shapes (B batch, T_o = ``n_obs_steps``, T_p = ``horizon``, T_a = ``n_action_steps``, D_s = 20 state,
D_p = 10 privileged, D_a = 17 action; layouts in :mod:`doorpass.layout`), all in real units:

* **observation batch** (``predict_chunk``)::

      {"images": {camera: (B, T_o, 3, H, W) uint8},   # cameras of config.cameras, (H, W) = image_shape
       "state": (B, T_o, D_s) float32,
       "privileged": (B, T_o, D_p) float32}           # only when config.use_privileged

* **training batch** (``compute_loss``): an observation batch plus::

      {"action": (B, T_p, D_a) float32,               # action[:, T_o - 1] is the current step's
       "action_is_pad": (B, T_p) bool}                # True where the window was edge-padded

Windows of this form come from :mod:`doorpass.data.windows`. A policy is stateless: the observation
history, the action queue and ACT's temporal ensemble of a running episode live in
:mod:`doorpass.runtime` (a :class:`doorpass.runtime.ChunkPredictor` behind a
:class:`doorpass.runtime.PolicyAdapter`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from doorpass.errors import ConfigError, DoorpassError
from doorpass.layout import position_action_pairs
from doorpass.policy.config import PolicyConfig
from doorpass.policy.encoders import ImageBackbone
from doorpass.policy.normalize import DatasetStats, Normalizer

Batch = Mapping[str, Any]
"""A training or observation batch as described in the module docstring."""


class PolicyInputError(DoorpassError):
    """A batch or observation lacks a key or has a shape or dtype the policy's config does not accept."""


class Policy(nn.Module, ABC):
    """Base of every policy: normalization inside, chunked prediction.

    Subclasses set ``config_class`` and implement :meth:`compute_loss` and :meth:`predict_chunk`.
    """

    config_class: ClassVar[type[PolicyConfig]] = PolicyConfig
    lora_scopes: ClassVar[tuple[str, ...]] = ()
    """Sub-modules whose convolutions and linear layers :func:`doorpass.policy.lora.add_lora` wraps."""

    def __init__(self, config: PolicyConfig, stats: DatasetStats) -> None:
        super().__init__()
        if type(config) is not self.config_class:
            raise ConfigError(
                f"{type(self).__name__} needs a {self.config_class.__name__}, got {type(config).__name__}"
            )
        self.config = config
        self.stats = dict(stats)
        """The dataset statistics the normalizer was built from (saved in checkpoints' JSON)."""
        dims = {"state": config.state_dim, "action": config.action_dim}
        if config.use_privileged:
            dims["privileged"] = config.privileged_dim
        self.normalizer = Normalizer(stats, dims, config.normalization)

    @property
    def name(self) -> str:
        """Registry name of this policy (``diffusion``, ``act``)."""
        return self.config.name

    @abstractmethod
    def compute_loss(self, batch: Batch) -> Tensor:
        """Training loss () of a training batch (real units); differentiable."""

    @abstractmethod
    def predict_chunk(self, obs: Batch, generator: torch.Generator | None = None) -> Tensor:
        """(B, T_p, D_a) actions in real units for an observation batch; ``[:, T_o - 1]`` is now.

        ``generator`` draws any sampling noise (diffusion), so equal generators give equal chunks.
        """

    def normalize_action(self, action: Tensor, state: Tensor) -> Tensor:
        """(B, T_p, D_a) real actions -> the normalized targets the model learns; ``state`` (B, T_o,
        D_s) gives the current measured positions when ``config.relative_positions``."""
        return self.normalizer.normalize("action", action - position_offset(self.config, state))

    def unnormalize_action(self, normalized: Tensor, state: Tensor) -> Tensor:
        """Inverse of :meth:`normalize_action`: (B, T_p, D_a) real, absolute actions."""
        return unnormalize_action(self.config, self.normalizer, normalized, state)

    def load_pretrained_encoders(self) -> None:
        """Fill every image backbone from ``config.encoder.pretrained_path`` when one is given
        (:func:`doorpass.policy.make_policy` calls this for a fresh policy; checkpoints do not)."""
        path = self.config.encoder.pretrained_path
        if path is None or not self.config.cameras:
            return
        for module in self.modules():
            if isinstance(module, ImageBackbone):
                module.load_pretrained(path)

    def parameter_count(self, trainable_only: bool = False) -> int:
        """Number of parameters (all, or only those with ``requires_grad``)."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad or not trainable_only)

    def parameter_counts(self) -> dict[str, int]:
        """Parameters per top-level part (``obs_encoder``, ``noise_net``, ACT's ``backbones``, ...)
        plus ``total`` and ``trainable``: JSON-ready (``bench/bench_policy_latency.py`` prints them)."""
        counts: dict[str, int] = {}
        for name, parameter in self.named_parameters():
            part = name.split(".", 1)[0]
            counts[part] = counts.get(part, 0) + parameter.numel()
        counts["total"] = self.parameter_count()
        counts["trainable"] = self.parameter_count(trainable_only=True)
        return counts

    def check_batch(self, batch: Batch, with_action: bool) -> int:
        """Raise :class:`PolicyInputError` naming the first key off the config; returns B."""
        c = self.config
        state = _tensor(batch, "state")
        if state.ndim != 3 or state.shape[1:] != (c.n_obs_steps, c.state_dim):
            raise PolicyInputError(f"state: expected (B, {c.n_obs_steps}, {c.state_dim}), got {tuple(state.shape)}")
        b = state.shape[0]
        if c.use_privileged:
            privileged = _tensor(batch, "privileged")
            expected = (b, c.n_obs_steps, c.privileged_dim)
            if tuple(privileged.shape) != expected:
                raise PolicyInputError(f"privileged: expected {expected}, got {tuple(privileged.shape)}")
        if c.cameras:
            images = batch.get("images")
            if not isinstance(images, Mapping):
                raise PolicyInputError(f"batch lacks 'images' (cameras {', '.join(c.cameras)})")
            for camera in c.cameras:
                if camera not in images:
                    raise PolicyInputError(f"images lack camera '{camera}' (have: {', '.join(images) or 'none'})")
                image = images[camera]
                expected = (b, c.n_obs_steps, 3, *c.image_shape)
                if tuple(image.shape) != expected or image.dtype != torch.uint8:
                    raise PolicyInputError(
                        f"images/{camera}: expected {expected} uint8, got {tuple(image.shape)} {image.dtype}"
                    )
        if with_action:
            action = _tensor(batch, "action")
            expected = (b, c.horizon, c.action_dim)
            if tuple(action.shape) != expected:
                raise PolicyInputError(f"action: expected {expected}, got {tuple(action.shape)}")
            is_pad = batch.get("action_is_pad")
            if is_pad is not None and (tuple(is_pad.shape) != (b, c.horizon) or is_pad.dtype != torch.bool):
                raise PolicyInputError(
                    f"action_is_pad: expected ({b}, {c.horizon}) bool, got {tuple(is_pad.shape)} {is_pad.dtype}"
                )
        return b


def position_offset(config: PolicyConfig, state: Tensor) -> Tensor:
    """(B, 1, D_a): the current measured lift and joint positions (from ``state`` (B, T, D_s), its
    last step) where ``config.relative_positions``, else 0."""
    offset = torch.zeros(state.shape[0], 1, config.action_dim, device=state.device, dtype=state.dtype)
    if config.relative_positions:
        action_index, state_index = position_action_pairs()
        offset[:, 0, list(action_index)] = state[:, -1, list(state_index)]
    return offset


def unnormalize_action(config: PolicyConfig, normalizer: Normalizer, normalized: Tensor, state: Tensor) -> Tensor:
    """(B, T_p, D_a) normalized chunk -> real, absolute actions; ``state`` (B, T, D_s) real units,
    its last step the current one (read only when ``config.relative_positions``). The one
    implementation of :meth:`Policy.unnormalize_action`, for runtimes that hold no policy."""
    return normalizer.unnormalize("action", normalized) + position_offset(config, state)


def _tensor(batch: Batch, key: str) -> Tensor:
    value = batch.get(key)
    if not isinstance(value, Tensor):
        raise PolicyInputError(f"batch lacks '{key}' as a tensor (got {type(value).__name__})")
    return value
