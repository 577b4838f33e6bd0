"""Train presets: every one resolves to a policy the registry builds; the ablations change only K."""

from __future__ import annotations

import numpy as np
import pytest

from doorpass.config import available_presets, config_to_dict
from doorpass.errors import ConfigError
from doorpass.policy.config import ACTConfig, DiffusionConfig
from doorpass.policy.normalize import FeatureStats
from doorpass.policy.registry import make_policy
from doorpass.services.trainer.config import TrainConfig, load_train_config, resolve_policy_config

PAPER_TABLE = ("paper", "shared-encoder", "denoise-100", "denoise-30", "denoise-20", "denoise-10", "act")


def test_the_paper_preset_is_the_dataclass_defaults():
    assert load_train_config("paper") == TrainConfig()
    policy = resolve_policy_config(TrainConfig())
    assert policy == DiffusionConfig()
    assert (policy.n_obs_steps, policy.horizon, policy.n_action_steps, policy.num_train_timesteps) == (3, 16, 8, 100)
    assert TrainConfig().steps == 100_000


def test_every_row_of_the_paper_table_and_the_small_presets_exist():
    assert set(PAPER_TABLE) | {"cpu-small", "state"} <= set(available_presets("train"))


@pytest.mark.parametrize("k", [100, 30, 20, 10])
def test_denoising_ablations_train_and_infer_with_k_steps(k):
    """The table's rows: K denoising steps in training and at inference (so inference time falls)."""
    policy = resolve_policy_config(load_train_config(f"denoise-{k}"))
    paper = config_to_dict(DiffusionConfig())
    assert policy.num_train_timesteps == k and policy.num_inference_steps == k
    changed = {key for key, value in config_to_dict(policy).items() if paper[key] != value}
    assert changed <= {"num_train_timesteps", "num_inference_steps"}


def test_shared_encoder_and_act_and_state_differ_from_paper_where_they_should():
    assert resolve_policy_config(load_train_config("shared-encoder")).encoder.share_across_cameras
    act = load_train_config("act")
    assert isinstance(resolve_policy_config(act), ACTConfig) and not act.ema.enabled
    state = resolve_policy_config(load_train_config("state"))
    assert state.cameras == () and state.use_privileged


def test_overrides_reach_the_policy_and_unknown_keys_are_refused():
    config = load_train_config("cpu-small", ["steps=7", "policy_overrides.num_inference_steps=5"])
    assert config.steps == 7 and resolve_policy_config(config).num_inference_steps == 5
    with pytest.raises(ConfigError, match="unknown config key 'optimizer.learning_rate'"):
        load_train_config("paper", ["optimizer.learning_rate=1"])
    with pytest.raises(ConfigError, match="policy.num_denoise"):
        resolve_policy_config(load_train_config("paper", ["policy_overrides.num_denoise=3"]))
    with pytest.raises(ConfigError, match="steps must be >= 1"):
        load_train_config("paper", ["steps=0"])


@pytest.mark.parametrize("name", ["cpu-small", "state", "act"])
def test_small_presets_build_and_count_their_parameters(name):
    rng = np.random.default_rng(0)
    stats = {key: FeatureStats.from_array(rng.normal(size=(8, dim))) for key, dim in (("state", 20), ("action", 17))}
    stats["privileged"] = FeatureStats.from_array(rng.normal(size=(8, 10)))
    policy = make_policy(resolve_policy_config(load_train_config(name)), stats)
    assert policy.parameter_count() == policy.parameter_count(trainable_only=True) > 100_000
