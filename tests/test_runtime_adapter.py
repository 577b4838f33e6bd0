"""The one way from observations to actions: layout, history padding, clamping, eval mode only."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from doorpass.data import EpisodeStore
from doorpass.data.windows import WindowDataset
from doorpass.policy import make_policy
from doorpass.policy.checkpoint import save_policy
from doorpass.policy.ema import EMA
from doorpass.runtime import PolicyAdapter, PolicyModeError, load_for_inference
from doorpass.runtime.adapter import PolicyFitError, check_fits
from policy_inputs import random_stats, tiny
from train_support import write_store

LOW, HIGH = np.full(17, -0.05, np.float32), np.full(17, 0.05, np.float32)


def _environment_observation(episode, t: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Step ``t`` of a stored episode as the environment hands it out: (H, W, 3) frames, state, privileged."""
    observation = {camera: frames[t] for camera, frames in episode.images.items()}
    observation["state"] = episode.state[t]
    return observation, episode.privileged[t]


@pytest.mark.parametrize("kind", ["state", "diffusion"])
def test_the_adapters_history_is_the_training_window_padding_included(tmp_path, kind):
    """At an episode's start the policy sees exactly the edge-padded window training gave it."""
    config = tiny(kind)
    store = EpisodeStore.open(write_store(tmp_path / "s.zarr", 1, steps=24, image=tuple(config.image_shape)))
    key = store.keys()[0]
    episode = store.read_episode(key)
    windows = WindowDataset(store, config, [key])
    adapter = PolicyAdapter(make_policy(config, random_stats(config)).eval(), LOW, HIGH)
    adapter.reset(seed=0)
    t_o = config.n_obs_steps
    for t in range(t_o):  # window i's current step is i - (T_o - 1) + (T_o - 1) = t
        adapter.act(*_environment_observation(episode, t))
        seen = adapter.policy.history_batch()
        window = windows[t]  # windows start at -(T_o - 1): the first T_o - 1 are edge-padded
        assert torch.equal(seen["state"][0], window["state"])
        if config.use_privileged:
            assert torch.equal(seen["privileged"][0], window["privileged"])
        for camera in config.cameras:
            assert seen["images"][camera].dtype == torch.uint8
            assert torch.equal(seen["images"][camera][0], window["images"][camera])


def test_actions_are_clamped_and_a_chunk_serves_t_a_steps(tmp_path):
    config = tiny("state")
    store = EpisodeStore.open(write_store(tmp_path / "s.zarr", 1, steps=24))
    episode = store.read_episode(store.keys()[0])
    adapter = PolicyAdapter(make_policy(config, random_stats(config)).eval(), LOW, HIGH)
    adapter.reset(seed=0)
    actions = [adapter.act(*_environment_observation(episode, t)) for t in range(2 * config.n_action_steps)]
    assert all(a.dtype == np.float32 and a.shape == (17,) for a in actions)
    assert all(np.all(a >= LOW) and np.all(a <= HIGH) for a in actions)
    assert len(adapter.chunk_seconds) == 2  # one chunk per T_a steps
    adapter.reset(seed=0)
    again = [adapter.act(*_environment_observation(episode, t)) for t in range(2 * config.n_action_steps)]
    assert all(np.array_equal(a, b) for a, b in zip(actions, again)), "the same seed must give the same actions"


def test_a_policy_in_training_mode_cannot_reach_inference(tmp_path):
    config = tiny("diffusion")
    policy = make_policy(config, random_stats(config))  # fresh policies are in training mode
    with pytest.raises(PolicyModeError, match="training mode"):
        PolicyAdapter(policy, LOW, HIGH)
    adapter = PolicyAdapter(policy.eval(), LOW, HIGH)
    policy.train()
    with pytest.raises(PolicyModeError):
        adapter.act({c: np.zeros((*config.image_shape, 3), np.uint8) for c in config.cameras} | {"state": np.zeros(20)})


def test_loading_for_inference_gives_the_ema_weights_in_eval_mode(tmp_path):
    config = tiny("diffusion")
    policy = make_policy(config, random_stats(config))
    ema = EMA(policy, power=0.75, max_decay=0.9999)
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(1.0)  # the raw weights move away from the EMA copy
    save_policy(tmp_path / "ckpt", policy, ema)
    loaded = load_for_inference(tmp_path / "ckpt", num_inference_steps=4)
    assert not loaded.training and all(not m.training for m in loaded.modules())
    assert all(not p.requires_grad for p in loaded.parameters())
    assert loaded.config.num_inference_steps == 4
    name, weight = next(iter(ema.model.state_dict().items()))
    assert torch.equal(loaded.state_dict()[name], weight)


def test_an_environment_that_does_not_fit_the_policy_is_named():
    config = tiny("diffusion")
    with pytest.raises(PolicyFitError, match="renders: none"):
        check_fits(config, {}, 20)
    with pytest.raises(PolicyFitError, match="180x240 frames"):
        check_fits(config, {c: (180, 240, 3) for c in config.cameras}, 20)
    with pytest.raises(PolicyFitError, match="state has 19"):
        check_fits(config, {c: (*config.image_shape, 3) for c in config.cameras}, 19)
