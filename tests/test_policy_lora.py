"""LoRA fine-tuning: only adapters train, merging keeps the actions, adapters survive checkpoints."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from doorpass.errors import ConfigError
from doorpass.policy import make_policy
from doorpass.policy.checkpoint import load_policy, save_policy
from doorpass.policy.lora import LoraSettings, add_lora, lora_settings, lora_targets, merge_lora
from policy_inputs import random_batch, random_stats, tiny

torch.set_num_threads(1)


def _fine_tuned(kind: str, rank: int = 4, steps: int = 3):
    torch.manual_seed(0)
    config = tiny(kind)
    policy = make_policy(config, random_stats(config))
    total = policy.parameter_count()
    add_lora(policy, LoraSettings(rank=rank))
    batch = random_batch(config, batch_size=3)
    before = {name: value.clone() for name, value in policy.state_dict().items()}
    optimizer = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-2)
    for _ in range(steps):
        optimizer.zero_grad()
        policy.compute_loss(batch).backward()
        optimizer.step()
    return policy, batch, before, total


@pytest.mark.parametrize("kind", ["diffusion", "act"])
def test_only_adapter_weights_change_when_fine_tuning(kind):
    policy, _, before, total = _fine_tuned(kind)
    changed = {name for name, value in policy.state_dict().items() if not torch.equal(value, before[name])}
    assert changed and all("lora_" in name for name in changed)
    trainable = policy.parameter_count(trainable_only=True)
    assert 0 < trainable < 0.2 * total  # rank 4 on layers of 16 to 64 channels
    assert trainable == sum(p.numel() for n, p in policy.named_parameters() if "lora_" in n)


def test_adapters_wrap_the_unet_and_every_camera_encoder():
    torch.manual_seed(0)
    config = tiny("diffusion")
    policy = make_policy(config, random_stats(config))
    targets = lora_targets(policy)
    assert any(t.startswith("noise_net.") and isinstance(policy.get_submodule(t), nn.Conv1d) for t in targets)
    assert any(t.startswith("noise_net.") and isinstance(policy.get_submodule(t), nn.Linear) for t in targets)
    for camera in config.cameras:
        assert any(t.startswith(f"obs_encoder.encoders.{camera}.") and isinstance(policy.get_submodule(t), nn.Conv2d)
                   for t in targets)
    assert not any(isinstance(policy.get_submodule(t), nn.ConvTranspose1d) for t in targets)


def test_adapters_reach_acts_attention_projections():
    config = tiny("act")
    policy = make_policy(config, random_stats(config))
    targets = set(lora_targets(policy))
    for block in ("encoder.0.attention", "decoder.0.attention", "decoder.0.cross_attention", "vae_encoder.0.attention"):
        assert {f"{block}.{p}_proj" for p in ("q", "k", "v", "out")} <= targets, block
    add_lora(policy, LoraSettings(rank=2))
    assert any("q_proj.lora_A" in name for name, p in policy.named_parameters() if p.requires_grad)


@pytest.mark.parametrize("kind", ["diffusion", "act"])
def test_merged_and_unmerged_policies_give_the_same_actions(kind):
    policy, batch, _, _ = _fine_tuned(kind)
    policy.eval()
    unmerged = policy.predict_chunk(batch, generator=torch.Generator().manual_seed(3))
    merge_lora(policy)
    assert lora_settings(policy) is None
    assert not any("lora_" in name or "base_layer" in name for name in policy.state_dict())
    merged = policy.predict_chunk(batch, generator=torch.Generator().manual_seed(3))
    assert torch.allclose(unmerged, merged, atol=1e-4)
    # The merged policy is a plain policy: it loads into a fresh one of the same config.
    fresh = make_policy(policy.config, policy.stats)
    fresh.load_state_dict(policy.state_dict())


def test_lora_checkpoints_restore_the_adapters(tmp_path):
    policy, batch, _, _ = _fine_tuned("state")
    policy.eval()
    expected = policy.predict_chunk(batch, generator=torch.Generator().manual_seed(3))
    save_policy(tmp_path / "ckpt", policy)
    loaded = load_policy(tmp_path / "ckpt")
    assert lora_settings(loaded) == LoraSettings(rank=4)
    assert torch.equal(loaded.predict_chunk(batch, generator=torch.Generator().manual_seed(3)), expected)


def test_lora_misuse_is_refused():
    policy, _, _, _ = _fine_tuned("state", steps=0)
    with pytest.raises(ConfigError, match="already carries LoRA"):
        add_lora(policy, LoraSettings(rank=2))
    merge_lora(policy)
    with pytest.raises(ConfigError, match="no LoRA adapters to merge"):
        merge_lora(policy)
    with pytest.raises(ConfigError, match="rank must be >= 1"):
        LoraSettings(rank=0)
