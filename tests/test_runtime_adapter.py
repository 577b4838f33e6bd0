"""The one way from observations to actions: layout, history padding, the action queue, ACT's
temporal ensemble, clamping, eval mode only, loading."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from doorpass.layout import PRIVILEGED_NAMES
from doorpass.data import EpisodeStore
from doorpass.data.windows import WindowDataset
from doorpass.policy import make_policy
from doorpass.policy.checkpoint import save_policy
from doorpass.policy.ema import EMA
from doorpass.runtime import (
    CachedTorchPredictor,
    NoObservationError,
    PolicyAdapter,
    PolicyModeError,
    TemporalEnsemble,
    TorchPredictor,
    load_for_inference,
    load_predictor,
)
from doorpass.runtime.adapter import PolicyFitError, check_fits
from policy_inputs import random_stats, tiny
from train_support import write_store

torch.set_num_threads(1)

LOW, HIGH = np.full(17, -0.05, np.float32), np.full(17, 0.05, np.float32)
WIDE = np.full(17, -1e6, np.float32), np.full(17, 1e6, np.float32)
"""Bounds no action reaches, where a test compares actions with chunks."""


def _policy(kind: str):
    torch.manual_seed(0)
    config = tiny(kind)
    return make_policy(config, random_stats(config)).eval()


def _observation(config, seed: int) -> dict[str, np.ndarray]:
    """An environment observation of ``config``'s cameras: (H, W, 3) uint8 frames and the (20,) state."""
    rng = np.random.default_rng(seed)
    observation = {c: rng.integers(0, 256, (*config.image_shape, 3), dtype=np.uint8) for c in config.cameras}
    observation["state"] = rng.normal(size=20).astype(np.float32)
    return observation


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
    adapter = PolicyAdapter(TorchPredictor(make_policy(config, random_stats(config)).eval()), LOW, HIGH)
    adapter.reset(seed=0)
    t_o = config.n_obs_steps
    for t in range(t_o):  # window i's current step is i - (T_o - 1) + (T_o - 1) = t
        adapter.act(*_environment_observation(episode, t))
        seen = adapter.predictor.history_batch()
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
    adapter = PolicyAdapter(TorchPredictor(make_policy(config, random_stats(config)).eval()), LOW, HIGH)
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
    for predictor in (TorchPredictor, CachedTorchPredictor):
        with pytest.raises(PolicyModeError, match="training mode"):
            predictor(policy)
        adapter = PolicyAdapter(predictor(policy.eval()), LOW, HIGH)
        policy.train()
        with pytest.raises(PolicyModeError):
            adapter.act(_observation(config, 0))


@pytest.mark.parametrize("predictor", [TorchPredictor, CachedTorchPredictor])
def test_a_chunk_before_any_observation_is_refused(predictor):
    with pytest.raises(NoObservationError, match="before any observe"):
        predictor(_policy("state")).predict()


@pytest.mark.parametrize("kind", ["diffusion", "state", "act", "act-state"])
def test_every_policy_kind_acts_through_the_adapter(kind):
    policy = _policy(kind)
    adapter = PolicyAdapter(TorchPredictor(policy), LOW, HIGH)
    adapter.reset(seed=0)
    privileged = np.zeros(len(PRIVILEGED_NAMES), np.float32)
    actions = [adapter.act(_observation(policy.config, t), privileged) for t in range(3)]
    assert all(a.shape == (17,) and a.dtype == np.float32 for a in actions)


def test_the_adapter_executes_t_a_actions_of_each_chunk_from_the_current_step():
    policy = _policy("state")
    config = policy.config
    observations = [_observation(config, t) for t in range(12)]
    privileged = np.zeros(len(PRIVILEGED_NAMES), np.float32)
    adapter = PolicyAdapter(TorchPredictor(policy), *WIDE)
    adapter.reset(seed=5)
    actions = [adapter.act(o, privileged) for o in observations]
    assert len(adapter.chunk_seconds) == 2  # steps 0 and 8 (T_a = 8)
    # The same chunks by hand: one predictor, one generator, chunks at steps 0 and 8.
    predictor, generator = TorchPredictor(policy), torch.Generator().manual_seed(5)
    chunks = []
    for t, o in enumerate(observations):
        predictor.observe({"state": torch.from_numpy(o["state"]), "privileged": torch.from_numpy(privileged)})
        if t % config.n_action_steps == 0:
            chunks.append(predictor.predict(generator))
    now = config.current_index
    expected = list(chunks[0][now : now + 8]) + list(chunks[1][now : now + 4])
    assert all(np.array_equal(a, e) for a, e in zip(actions, expected, strict=True))
    # After step 11 the predictor holds steps 9, 10, 11; at an episode's start the first one, T_o times.
    held = predictor.history_batch()["state"][0, :, 0]
    assert torch.equal(held, torch.tensor([o["state"][0] for o in observations[9:]]))
    predictor.reset()
    predictor.observe({"state": torch.from_numpy(observations[0]["state"]), "privileged": torch.from_numpy(privileged)})
    assert torch.equal(predictor.history_batch()["state"][0], torch.from_numpy(observations[0]["state"]).expand(3, -1))


def test_act_temporal_ensembling_averages_every_chunk_that_covers_now():
    policy = _policy("act-state")
    coeff = policy.config.temporal_ensemble_coeff
    privileged = np.zeros(len(PRIVILEGED_NAMES), np.float32)
    observations = [_observation(policy.config, t) for t in range(5)]
    batches = [{"state": torch.from_numpy(o["state"])[None, None], "privileged": torch.zeros(1, 1, len(PRIVILEGED_NAMES))} for o in observations]
    chunks = [policy.predict_chunk(batch)[0] for batch in batches]
    adapter = PolicyAdapter(TorchPredictor(policy), *WIDE)
    adapter.reset(seed=0)
    for t, obs in enumerate(observations):
        action = adapter.act(obs, privileged)
        # chunk i (predicted at step i) holds its prediction for step t at index t - i; i = 0 is oldest.
        weights = torch.exp(-coeff * torch.arange(t + 1, dtype=torch.float32))
        predictions = torch.stack([chunks[i][t - i] for i in range(t + 1)])
        expected = (weights[:, None] * predictions).sum(0) / weights.sum()
        assert np.allclose(action, expected.numpy(), atol=1e-5)
    assert len(adapter.chunk_seconds) == 5  # a chunk every step


def test_a_temporal_ensemble_that_skips_steps_averages_the_chunks_it_was_given():
    """A served robot's unpredicted steps (advance > 1) drop out: step t averages the chunks
    predicted at the steps given that cover t, oldest first, with ACT's weights."""
    coeff, length = 0.3, 5
    chunks = {t: np.random.default_rng(t).normal(size=(length, 2)).astype(np.float32) for t in (0, 1, 3, 4, 10)}
    ensemble = TemporalEnsemble(coeff)
    given = []
    for t in sorted(chunks):
        action = ensemble.update(chunks[t], advance=t - given[-1] if given else 1)
        given.append(t)
        covering = [s for s in given if t - s < length]  # oldest first
        weights = np.exp(-coeff * np.arange(len(covering)))
        expected = sum(w * chunks[s][t - s] for w, s in zip(weights, covering)) / weights.sum()
        assert np.allclose(action, expected, atol=1e-6), t
    assert np.array_equal(action, chunks[10][0])  # 6 steps on: nothing earlier covers step 10
    with pytest.raises(ValueError, match="advance must be at least 1"):
        ensemble.update(chunks[0], advance=0)


def test_load_predictor_picks_the_cached_predictor_for_diffusion_and_the_plain_one_for_act(tmp_path):
    for kind, expected in [("state", CachedTorchPredictor), ("act-state", TorchPredictor)]:
        save_policy(tmp_path / kind, make_policy(tiny(kind), random_stats(tiny(kind))))
        predictor = load_predictor(tmp_path / kind)
        assert type(predictor) is expected and not predictor.policy.training
    assert load_predictor(tmp_path / "state", num_inference_steps=4).config.num_inference_steps == 4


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


@pytest.mark.parametrize("predictor", [TorchPredictor, CachedTorchPredictor])
def test_the_environment_may_reuse_its_buffers_after_a_step(predictor):
    """A predictor keeps observations until their window passes; the adapter hands it copies."""
    policy = _policy("diffusion")
    config = policy.config
    buffer = _observation(config, 0)
    first = {key: value.copy() for key, value in buffer.items()}
    reused = PolicyAdapter(predictor(policy), *WIDE)
    fresh = PolicyAdapter(predictor(policy), *WIDE)
    reused.reset(seed=1)
    fresh.reset(seed=1)
    reused.act(buffer)
    fresh.act(first)
    for t in range(1, 9):  # the chunk at step 8 holds steps 6, 7, 8
        step = _observation(config, t)
        for key, value in step.items():
            buffer[key][...] = value  # the environment writes the next frame into the same arrays
        np.testing.assert_array_equal(reused.act(buffer), fresh.act(step))
