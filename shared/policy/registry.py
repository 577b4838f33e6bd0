"""Policy names -> (config class, policy class), and presets -> configs.

The built-in policies are ``diffusion`` (the paper's) and ``act`` (its baseline). A user adds
another (SmolVLA, say, from local weights) by subclassing :class:`doorpass.policy.Policy` with its
own :class:`doorpass.policy.PolicyConfig` subclass and calling :func:`register_policy`; the trainer,
evaluator, checkpoints and gateway then handle it by name.
"""

from __future__ import annotations

from collections.abc import Sequence

from doorpass.config import config_from_mapping, load_preset
from doorpass.errors import ConfigError
from doorpass.policy.act import ACTPolicy
from doorpass.policy.base import Policy
from doorpass.policy.config import PolicyConfig, PolicySpec
from doorpass.policy.diffusion import DiffusionPolicy
from doorpass.policy.normalize import DatasetStats

PRESET_FAMILY = "policy"
"""Presets are ``configs/policy/<name>.yaml``."""

_POLICIES: dict[str, type[Policy]] = {}


def register_policy(policy_class: type[Policy]) -> type[Policy]:
    """Make ``policy_class`` available under ``policy_class.config_class.name``; returns it."""
    name = policy_class.config_class.name
    if not name:
        raise ConfigError(f"{policy_class.config_class.__name__} must set a class-level 'name'")
    if name in _POLICIES and _POLICIES[name] is not policy_class:
        raise ConfigError(f"a policy named '{name}' is already registered ({_POLICIES[name].__name__})")
    _POLICIES[name] = policy_class
    return policy_class


def available_policies() -> list[str]:
    return sorted(_POLICIES)


def policy_class(name: str) -> type[Policy]:
    """The policy class registered as ``name``."""
    try:
        return _POLICIES[name]
    except KeyError:
        raise ConfigError(f"unknown policy '{name}' (known: {', '.join(available_policies())})") from None


def config_class(name: str) -> type[PolicyConfig]:
    """The config class of the policy registered as ``name``."""
    return policy_class(name).config_class


def config_from_spec(spec: PolicySpec) -> PolicyConfig:
    """Build the config a :class:`PolicySpec` describes (strict: unknown keys are refused)."""
    return config_from_mapping(config_class(spec.type), spec.params, where="policy")


def load_policy_config(preset: str, overrides: Sequence[str] = ()) -> PolicyConfig:
    """The config of policy preset ``preset``; ``overrides`` like ``params.num_inference_steps=30``."""
    return config_from_spec(load_preset(PolicySpec, PRESET_FAMILY, preset, overrides))


def make_policy(config: PolicyConfig, stats: DatasetStats) -> Policy:
    """A freshly initialized policy of the kind ``config`` describes, normalizing with ``stats``;
    image encoders start from ``config.encoder.pretrained_path`` when one is given."""
    policy = policy_class(config.name)(config, stats)
    policy.load_pretrained_encoders()
    return policy


register_policy(DiffusionPolicy)
register_policy(ACTPolicy)
