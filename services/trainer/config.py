"""The training run's configuration: which policy, how it is optimized, how data is fed.

Defaults are the paper's protocol (100k steps) with the optimizer settings of diffusion_policy, which
the paper builds on and does not restate (AdamW, lr 1e-4, betas (0.95, 0.999), weight decay 1e-6,
500 warmup steps then cosine decay, batch 64, EMA with power 0.75). ``configs/train/paper.yaml`` is
the empty overlay; the other presets there hold only what differs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from doorpass.config import load_preset
from doorpass.errors import ConfigError
from doorpass.policy.config import PolicyConfig, PolicySpec

PRESET_FAMILY = "train"


@dataclass
class OptimizerConfig:
    """AdamW with linear warmup and cosine decay of the learning rate."""

    lr: float = 1.0e-4
    """Peak learning rate, reached after ``warmup_steps``."""
    betas: tuple[float, float] = (0.95, 0.999)
    weight_decay: float = 1.0e-6
    warmup_steps: int = 500
    final_lr_fraction: float = 0.0
    """Learning rate at the last step as a fraction of ``lr`` (end of the cosine)."""
    max_grad_norm: float | None = None
    """Clip the global gradient norm to this; ``None`` does not clip (the norm is logged either way)."""


@dataclass
class EmaConfig:
    """Exponential moving average of the weights, kept for evaluation and export."""

    enabled: bool = True
    power: float = 0.75
    """Decay after n updates: ``min(max_decay, 1 - (1 + n) ** -power)`` (:class:`doorpass.policy.ema.EMA`)."""
    max_decay: float = 0.9999


@dataclass
class DataConfig:
    """How training windows reach the model."""

    num_workers: int = 4
    """DataLoader worker processes (0 loads in the training process)."""
    prefetch_factor: int = 4
    """Batches each worker keeps ready."""
    min_episodes: int = 1
    """Refuse to train on a store with fewer successful episodes than this."""


@dataclass
class TrainConfig:
    """One training run: a policy preset (``configs/policy``) with changes, and how to train it."""

    policy: str = "paper"
    """Policy preset under ``configs/policy`` (the policy's one home of its values)."""
    policy_overrides: dict[str, Any] = field(default_factory=dict)
    """Fields of that preset's policy config that this run changes, e.g. ``{num_train_timesteps: 30}``."""
    optimizer: OptimizerConfig = field(default_factory=OptimizerConfig)
    ema: EmaConfig = field(default_factory=EmaConfig)
    data: DataConfig = field(default_factory=DataConfig)
    steps: int = 100_000
    """Optimizer steps (the paper trains 100k)."""
    batch_size: int = 64
    """Windows per step, summed over all workers of a distributed run."""
    checkpoint_every: int = 20_000
    """Steps between checkpoints (the paper evaluates every 20k); the last step always checkpoints."""
    log_every: int = 10
    """Steps between MLflow requests; every step's metrics are logged, sent in batches."""
    seed: int = 0
    bf16: bool = True
    """Autocast the forward pass to bfloat16 on CUDA (ignored on the CPU)."""

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "checkpoint_every", "log_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"train: {name} must be >= 1, got {getattr(self, name)}")
        if self.optimizer.lr <= 0:
            raise ConfigError(f"train: optimizer.lr must be > 0, got {self.optimizer.lr}")
        if self.data.num_workers < 0 or self.data.min_episodes < 1:
            raise ConfigError("train: data.num_workers must be >= 0 and data.min_episodes >= 1")


def load_train_config(name: str, overrides: Sequence[str] = ()) -> TrainConfig:
    """Preset ``configs/train/<name>.yaml`` with ``--set`` style ``overrides`` applied."""
    return load_preset(TrainConfig, PRESET_FAMILY, name, overrides)


def resolve_policy_config(config: TrainConfig) -> PolicyConfig:
    """The policy config a run trains: its preset with ``policy_overrides`` merged in (strict)."""
    from doorpass.policy.registry import PRESET_FAMILY as POLICY_FAMILY
    from doorpass.policy.registry import config_from_spec

    spec = load_preset(PolicySpec, POLICY_FAMILY, config.policy)
    return config_from_spec(PolicySpec(type=spec.type, params=_merge(spec.params, config.policy_overrides)))


def _merge(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        both_mappings = isinstance(value, Mapping) and isinstance(out.get(key), Mapping)
        out[key] = _merge(out[key], value) if both_mappings else value
    return out
