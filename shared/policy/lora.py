"""LoRA fine-tuning with PEFT: low-rank adapters on a policy's convolutions and linear layers.

:func:`add_lora` wraps every ``Conv1d``, ``Conv2d`` and ``Linear`` under the policy's
``lora_scopes`` (the diffusion U-Net and image encoders; ACT's encoders and transformer) and freezes
everything else; :func:`merge_lora` folds the adapters into plain layers for export. ACT's attention
projections are plain ``Linear`` layers (:class:`doorpass.policy.act.Attention`), so they are
adapted too; PEFT cannot wrap ``ConvTranspose1d`` (the U-Net's upsampling stays frozen). PEFT
adapts ``Conv1d`` from release 0.15 on (the project's lower bound).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from torch import nn

from doorpass.errors import ConfigError
from doorpass.policy.base import Policy

_SETTINGS_ATTR = "_doorpass_lora"
_ADAPTER = "default"
_WRAPPABLE = (nn.Conv1d, nn.Conv2d, nn.Linear)


@dataclass(frozen=True)
class LoraSettings:
    """Adapter rank R, scale alpha (the update is alpha / R * B A) and dropout on the adapter input."""

    rank: int
    alpha: float | None = None
    """``None``: alpha = R (scale 1)."""
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if self.rank < 1:
            raise ConfigError(f"LoRA rank must be >= 1, got {self.rank}")

    def to_json(self) -> dict[str, Any]:
        return {"rank": self.rank, "alpha": self.alpha, "dropout": self.dropout}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "LoraSettings":
        return cls(rank=int(data["rank"]), alpha=data.get("alpha"), dropout=float(data.get("dropout", 0.0)))


def lora_targets(policy: Policy) -> list[str]:
    """Full names of the layers :func:`add_lora` wraps."""
    scopes = policy.lora_scopes
    return [
        name
        for name, module in policy.named_modules()
        if isinstance(module, _WRAPPABLE) and any(name == scope or name.startswith(f"{scope}.") for scope in scopes)
    ]


def add_lora(policy: Policy, settings: LoraSettings) -> Policy:
    """Wrap ``policy``'s layers with rank-R adapters in place, freeze all but the adapters; returns it."""
    from peft import LoraConfig, inject_adapter_in_model

    if lora_settings(policy) is not None:
        raise ConfigError("this policy already carries LoRA adapters (merge them first)")
    targets = lora_targets(policy)
    if not targets:
        raise ConfigError(f"{type(policy).__name__} has no layers LoRA can wrap (lora_scopes is empty)")
    config = LoraConfig(
        r=settings.rank,
        lora_alpha=settings.alpha if settings.alpha is not None else settings.rank,
        lora_dropout=settings.dropout,
        target_modules=targets,
    )
    inject_adapter_in_model(config, policy, adapter_name=_ADAPTER)
    for name, parameter in policy.named_parameters():
        parameter.requires_grad_("lora_" in name)
    setattr(policy, _SETTINGS_ATTR, settings)
    return policy


def lora_settings(policy: Policy) -> LoraSettings | None:
    """The settings of the adapters ``policy`` carries, or ``None``."""
    return getattr(policy, _SETTINGS_ATTR, None)


def merge_lora(policy: Policy) -> Policy:
    """Fold the adapters into their base layers and put the plain layers back; returns ``policy``
    (in place), whose state dict then has the keys of a policy never given adapters."""
    from peft.tuners.lora import LoraLayer

    if lora_settings(policy) is None:
        raise ConfigError("this policy carries no LoRA adapters to merge")
    wrapped = [(name, module) for name, module in policy.named_modules() if isinstance(module, LoraLayer)]
    for name, module in wrapped:
        module.merge(adapter_names=[_ADAPTER])
        parent_name, _, child = name.rpartition(".")
        parent = policy.get_submodule(parent_name) if parent_name else policy
        setattr(parent, child, module.get_base_layer())
    delattr(policy, _SETTINGS_ATTR)
    for parameter in policy.parameters():
        parameter.requires_grad_(True)
    return policy
