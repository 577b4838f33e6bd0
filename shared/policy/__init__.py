"""Policy models every service shares: the paper's diffusion policy, the ACT baseline, their configs
and presets, normalization from dataset statistics, EMA, checkpoints and LoRA fine-tuning.

``docs/policies.md`` describes the interface and the batch format; :mod:`doorpass.policy.base` gives
the tensor shapes.
"""

from doorpass.policy.act import ACTPolicy
from doorpass.policy.base import Batch, Policy, PolicyInputError
from doorpass.policy.config import ACTConfig, DiffusionConfig, EncoderConfig, PolicyConfig, PolicySpec
from doorpass.policy.diffusion import DiffusionPolicy
from doorpass.policy.normalize import DatasetStats, FeatureStats, StatsError, stats_from_json, stats_to_json
from doorpass.policy.registry import (
    available_policies,
    config_class,
    config_from_spec,
    load_policy_config,
    make_policy,
    policy_class,
    register_policy,
)

__all__ = [
    "ACTConfig",
    "ACTPolicy",
    "Batch",
    "DatasetStats",
    "DiffusionConfig",
    "DiffusionPolicy",
    "EncoderConfig",
    "FeatureStats",
    "Policy",
    "PolicyConfig",
    "PolicyInputError",
    "PolicySpec",
    "StatsError",
    "available_policies",
    "config_class",
    "config_from_spec",
    "load_policy_config",
    "make_policy",
    "policy_class",
    "register_policy",
    "stats_from_json",
    "stats_to_json",
]
