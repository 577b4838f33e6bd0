"""The registry and presets: policies by name, every preset loads, a user adds a policy of their own."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import pytest
import torch
from torch import nn

from doorpass.config import available_presets
from doorpass.errors import ConfigError
from doorpass.policy import (
    ACTConfig,
    DiffusionConfig,
    Policy,
    PolicyConfig,
    available_policies,
    load_policy_config,
    make_policy,
    policy_class,
    register_policy,
)
from doorpass.policy.checkpoint import load_policy, save_policy
from doorpass.policy.registry import PRESET_FAMILY
from doorpass.runtime import TorchPredictor
from policy_inputs import random_batch, random_stats

torch.set_num_threads(1)


def test_every_preset_loads_with_the_papers_horizons():
    presets = available_presets(PRESET_FAMILY)
    paper_table = {"paper", "shared-encoder", "denoise-100", "denoise-30", "denoise-20", "act"}
    assert paper_table | {"denoise-10", "cpu-small", "state", "act-cpu-small"} <= set(presets)
    for name in presets:
        config = load_policy_config(name)
        assert (config.n_obs_steps, config.horizon, config.n_action_steps) == (
            (1, 16, 8) if isinstance(config, ACTConfig) else (3, 16, 8)
        )


def test_paper_preset_is_the_papers_method():
    config = load_policy_config("paper")
    assert config == DiffusionConfig()
    assert config.encoder.backbone == "resnet18" and config.encoder.pretrained_path is None
    assert not config.encoder.share_across_cameras and config.cameras == ("head", "left_wrist", "right_wrist")
    assert (config.num_train_timesteps, config.num_inference_steps, config.beta_schedule) == (100, 10, "cosine")
    assert config.prediction_type == "epsilon" and config.down_dims == (256, 512, 1024)
    ablation = load_policy_config("denoise-30")
    assert (ablation.num_train_timesteps, ablation.num_inference_steps) == (30, 30)
    assert load_policy_config("paper", ["params.num_inference_steps=20"]).num_inference_steps == 20


def test_unknown_policies_and_presets_are_named():
    with pytest.raises(ConfigError, match="unknown policy 'smolvla' \\(known: act, diffusion"):
        policy_class("smolvla")
    with pytest.raises(ConfigError, match="unknown policy preset 'nope'"):
        load_policy_config("nope")


@dataclass
class MeanActionConfig(PolicyConfig):
    """A user's own policy: predicts a learned constant chunk (stands in for, e.g., SmolVLA)."""

    name: ClassVar[str] = "mean-action"
    cameras: tuple[str, ...] = ()


class MeanActionPolicy(Policy):
    config_class = MeanActionConfig

    def __init__(self, config: MeanActionConfig, stats) -> None:
        super().__init__(config, stats)
        self.chunk = nn.Parameter(torch.zeros(config.horizon, config.action_dim))

    def compute_loss(self, batch):
        self.check_batch(batch, with_action=True)
        return (self.chunk - self.normalizer.normalize("action", batch["action"])).pow(2).mean()

    @torch.no_grad()
    def predict_chunk(self, obs, generator=None):
        b = self.check_batch(obs, with_action=False)
        return self.normalizer.unnormalize("action", self.chunk).expand(b, -1, -1)


def test_a_user_policy_registers_and_works_with_presets_checkpoints_and_actions(tmp_path):
    register_policy(MeanActionPolicy)
    assert "mean-action" in available_policies()
    config = MeanActionConfig()
    policy = make_policy(config, random_stats(config))
    batch = random_batch(config)
    policy.compute_loss(batch).backward()
    save_policy(tmp_path / "ckpt", policy)
    loaded = load_policy(tmp_path / "ckpt", expect=config)
    assert isinstance(loaded, MeanActionPolicy)
    predictor = TorchPredictor(loaded)
    predictor.observe({"state": torch.zeros(20)})
    assert predictor.predict().shape == (config.horizon, 17)
    with pytest.raises(ConfigError, match="already registered"):

        class Impostor(MeanActionPolicy):
            pass

        register_policy(Impostor)
