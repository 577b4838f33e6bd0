"""Train presets: every one resolves to a policy the registry builds; the ablations change only K."""

from __future__ import annotations

import numpy as np
import pytest

from doorpass.config import available_presets, config_to_dict
from doorpass.errors import ConfigError
from doorpass.layout import CAMERAS, PRIVILEGED_NAMES
from doorpass.policy.config import ACTConfig, DiffusionConfig
from doorpass.policy.normalize import FeatureStats
from doorpass.policy.registry import make_policy
from doorpass.services.trainer.config import load_train_config, resolve_policy_config

PAPER_TABLE = ("paper", "shared-encoder", "denoise-100", "denoise-30", "denoise-20", "denoise-10", "act")


PAPER_PROTOCOL = {
    "policy": "paper", "steps": 100_000, "batch_size": 64, "checkpoint_every": 20_000, "seed": 0,
    "optimizer.lr": 1.0e-4, "optimizer.betas": [0.95, 0.999], "optimizer.weight_decay": 1.0e-6,
    "optimizer.warmup_steps": 500, "optimizer.final_lr_fraction": 0.0, "optimizer.max_grad_norm": None,
    "ema.enabled": True, "ema.power": 0.75, "ema.max_decay": 0.9999, "bf16": True,
}  # fmt: skip
"""The paper's training protocol with diffusion_policy's optimizer (``docs/training.md``), written out."""

PAPER_POLICY = {
    "n_obs_steps": 3, "horizon": 16, "n_action_steps": 8, "down_dims": [256, 512, 1024],
    "num_train_timesteps": 100, "num_inference_steps": 10, "prediction_type": "epsilon",
    "beta_schedule": "cosine", "encoder.backbone": "resnet18", "encoder.share_across_cameras": False,
}  # fmt: skip
"""The paper's diffusion policy (``docs/policies.md``), written out."""


def _flat(config) -> dict:
    """``config_to_dict`` of a config as ``{"a.b": value}``."""
    return _flat_mapping(config_to_dict(config))


def _flat_mapping(mapping: dict) -> dict:
    out = {}
    for key, value in mapping.items():
        if isinstance(value, dict):
            out.update({f"{key}.{sub}": item for sub, item in _flat_mapping(value).items()})
        else:
            out[key] = value
    return out


def _differences(config, reference) -> dict:
    """``{"a.b": (config's value, reference's value)}`` where two configs differ."""
    mine, theirs = _flat(config), _flat(reference)
    return {key: (mine.get(key), theirs.get(key)) for key in mine.keys() | theirs.keys() if mine.get(key) != theirs.get(key)}


def test_the_paper_preset_holds_the_papers_protocol_and_policy():
    paper = load_train_config("paper")
    assert {key: _flat(paper)[key] for key in PAPER_PROTOCOL} == PAPER_PROTOCOL
    policy = resolve_policy_config(paper)
    assert isinstance(policy, DiffusionConfig) and policy.cameras == CAMERAS
    assert {key: _flat(policy)[key] for key in PAPER_POLICY} == PAPER_POLICY


def test_every_row_of_the_paper_table_and_the_small_presets_exist():
    assert set(PAPER_TABLE) | {"cpu-small", "state"} <= set(available_presets("train"))


@pytest.mark.parametrize("k", [100, 30, 20, 10])
def test_denoising_ablations_train_and_infer_with_k_steps(k):
    """The table's rows: the paper's run, but K denoising steps in training and at inference."""
    paper, ablation = load_train_config("paper"), load_train_config(f"denoise-{k}")
    assert _differences(ablation, paper) == {"policy": (f"denoise-{k}", "paper")}
    changed = _differences(resolve_policy_config(ablation), resolve_policy_config(paper))
    expected = {"num_train_timesteps": (k, 100), "num_inference_steps": (k, 10)}
    assert changed == {key: values for key, values in expected.items() if values[0] != values[1]}


def test_shared_encoder_act_and_state_differ_from_paper_where_they_should_and_nowhere_else():
    paper = load_train_config("paper")
    shared = load_train_config("shared-encoder")
    assert _differences(shared, paper) == {"policy": ("shared-encoder", "paper")}
    assert _differences(resolve_policy_config(shared), resolve_policy_config(paper)) == {
        "encoder.share_across_cameras": (True, False)
    }
    act = load_train_config("act")
    assert isinstance(resolve_policy_config(act), ACTConfig)
    assert _differences(act, paper) == {  # ACT's own settings (Zhao et al. 2023)
        "policy": ("act", "paper"), "batch_size": (8, 64), "optimizer.lr": (1.0e-5, 1.0e-4),
        "optimizer.weight_decay": (1.0e-4, 1.0e-6), "optimizer.warmup_steps": (0, 500), "ema.enabled": (False, True),
    }  # fmt: skip
    state = resolve_policy_config(load_train_config("state"))
    assert state.cameras == () and state.use_privileged
    act_state = load_train_config("act-state")
    assert _differences(act_state, load_train_config("state")) == {  # ACT's lr scaled to batch 64
        "policy": ("act-state", "state"), "optimizer.lr": (1.0e-4, 3.0e-4),
        "optimizer.weight_decay": (1.0e-4, 1.0e-6), "ema.enabled": (False, True),
    }  # fmt: skip
    act_state_policy = resolve_policy_config(act_state)
    assert isinstance(act_state_policy, ACTConfig)
    assert act_state_policy.cameras == () and act_state_policy.use_privileged


def test_the_visual_recipe_is_cpu_small_on_small_frames_with_colour_jitter():
    """``cpu-visual`` is the command line its figures were measured with, as a preset."""
    measured = load_train_config("cpu-small", [
        "steps=18000", "batch_size=64", "checkpoint_every=2000", "policy_overrides.image_shape=[48, 64]",
        "policy_overrides.encoder.color_jitter.brightness=0.2", "policy_overrides.encoder.color_jitter.contrast=0.2",
        "policy_overrides.encoder.color_jitter.saturation=0.3", "policy_overrides.encoder.color_jitter.hue=0.08",
    ])  # fmt: skip
    visual = load_train_config("cpu-visual")
    assert _differences(visual, measured) == {}
    assert _differences(resolve_policy_config(visual), resolve_policy_config(measured)) == {}
    small = resolve_policy_config(load_train_config("cpu-small"))
    assert _differences(resolve_policy_config(visual), small) == {
        "image_shape": ([48, 64], [180, 240]), "encoder.color_jitter.brightness": (0.2, 0.0),
        "encoder.color_jitter.contrast": (0.2, 0.0), "encoder.color_jitter.saturation": (0.3, 0.0),
        "encoder.color_jitter.hue": (0.08, 0.0),
    }  # fmt: skip


def test_overrides_reach_the_policy_and_unknown_keys_are_refused():
    config = load_train_config("cpu-small", ["steps=7", "policy_overrides.num_inference_steps=5"])
    assert config.steps == 7 and resolve_policy_config(config).num_inference_steps == 5
    with pytest.raises(ConfigError, match="unknown config key 'optimizer.learning_rate'"):
        load_train_config("paper", ["optimizer.learning_rate=1"])
    with pytest.raises(ConfigError, match="policy.num_denoise"):
        resolve_policy_config(load_train_config("paper", ["policy_overrides.num_denoise=3"]))
    with pytest.raises(ConfigError, match="steps must be >= 1"):
        load_train_config("paper", ["steps=0"])


@pytest.mark.parametrize("name", ["cpu-small", "cpu-visual", "state", "act", "act-state"])
def test_small_presets_build_and_count_their_parameters(name):
    rng = np.random.default_rng(0)
    stats = {key: FeatureStats.from_array(rng.normal(size=(8, dim))) for key, dim in (("state", 20), ("action", 17))}
    stats["privileged"] = FeatureStats.from_array(rng.normal(size=(8, len(PRIVILEGED_NAMES))))
    policy = make_policy(resolve_policy_config(load_train_config(name)), stats)
    assert policy.parameter_count() == policy.parameter_count(trainable_only=True) > 100_000
