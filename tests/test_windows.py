"""Training windows: the diffusion_policy sampler's edge padding, episode boundaries, the store dataset."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from doorpass.layout import PRIVILEGED_NAMES
from doorpass.data.store import EpisodeStore
from doorpass.data.schema import StoreShapes
from doorpass.data.synthetic import synthetic_episode
from doorpass.data.windows import WindowDataset, WindowError, WindowLayout, window_index
from doorpass.policy import load_policy_config
from doorpass.policy.config import DiffusionConfig

PAPER = WindowLayout(n_obs_steps=3, horizon=16, n_action_steps=8)


def test_layout_pads_t_o_minus_1_before_and_t_a_minus_1_after():
    assert (PAPER.pad_before, PAPER.pad_after) == (2, 7)
    starts = PAPER.starts(40)
    assert starts[0] == -2  # the first window's last observation is the episode's first step
    assert starts[-1] == 40 - 16 + 7  # the last window ends T_a - 1 steps past the episode
    assert len(starts) == 40 - 16 + 2 + 7 + 1


def test_first_and_last_windows_repeat_the_edge_steps_and_flag_them():
    length = 40
    steps, is_pad = PAPER.steps(PAPER.starts(length)[0], length)
    assert steps.tolist() == [0, 0, 0, *range(1, 14)]
    assert is_pad.tolist() == [True, True] + [False] * 14

    steps, is_pad = PAPER.steps(PAPER.starts(length)[-1], length)
    assert steps.tolist() == [*range(31, 40), *[39] * 7]
    assert is_pad.tolist() == [False] * 9 + [True] * 7
    assert not is_pad[PAPER.n_obs_steps - 1]  # the current step itself is never padding


def test_current_steps_run_from_the_first_step_to_t_a_minus_1_before_the_end_once_each():
    length = 30
    current = [int(s) + PAPER.n_obs_steps - 1 for s in PAPER.starts(length)]
    assert current == list(range(0, length - PAPER.horizon + PAPER.pad_before + PAPER.pad_after + 1))
    for start in PAPER.starts(length):
        steps, is_pad = PAPER.steps(int(start), length)
        executed = slice(PAPER.n_obs_steps - 1, PAPER.n_obs_steps - 1 + PAPER.n_action_steps)
        assert is_pad[executed].sum() <= 1  # at most the last executed action repeats the final one
        assert (np.diff(steps) >= 0).all()


def test_no_window_crosses_episodes_on_concatenated_arrays():
    lengths = [20, 35, 17]
    ends = np.cumsum(lengths)
    flat = np.arange(ends[-1])  # step values tell which episode a step came from
    episode_of = np.repeat(np.arange(len(lengths)), lengths)
    index = window_index(lengths, PAPER)
    assert len(index) == sum(len(PAPER.starts(n)) for n in lengths)
    for episode, start in index:
        steps, _ = PAPER.steps(int(start), lengths[episode])
        offset = ends[episode] - lengths[episode]
        taken = flat[offset + steps]
        assert (episode_of[taken] == episode).all()


def test_an_episode_shorter_than_a_window_gives_windows_only_if_padding_covers_it():
    shortest = PAPER.horizon - PAPER.pad_before - PAPER.pad_after  # 7 steps
    assert len(PAPER.starts(shortest - 1)) == 0
    assert len(PAPER.starts(shortest)) == 1


@pytest.fixture(scope="module")
def small_store(tmp_path_factory):
    path = tmp_path_factory.mktemp("windows") / "store.zarr"
    store = EpisodeStore.open_for_writing(path, StoreShapes.for_images(48, 64), "test")
    for index, steps in enumerate((20, 26)):
        store.write(synthetic_episode(0, index, steps=steps, image_size=(48, 64)))
    return EpisodeStore.open(path)


def _small_visual_config() -> DiffusionConfig:
    frames = ["params.image_shape=[48, 64]", "params.encoder.resize_shape=null"]
    return load_policy_config("cpu-small", frames + ["params.encoder.crop_shape=[44, 58]"])


def test_dataset_samples_match_the_episode_arrays_with_padding(small_store):
    config = _small_visual_config()
    data = WindowDataset(small_store, config)
    keys = small_store.keys()
    assert len(data) == len(PAPER.starts(20)) + len(PAPER.starts(26))
    first = data[0]
    episode = small_store.read_episode(keys[0])
    assert first["images"]["head"].shape == (3, 3, 48, 64) and first["images"]["head"].dtype == torch.uint8
    assert first["state"].shape == (3, 20) and first["action"].shape == (16, 17)
    for camera in config.cameras:
        expected = np.stack([episode.images[camera][t] for t in (0, 0, 0)]).transpose(0, 3, 1, 2)
        assert np.array_equal(first["images"][camera].numpy(), expected)
    assert np.array_equal(first["state"].numpy(), episode.state[[0, 0, 0]])
    assert np.array_equal(first["action"].numpy(), episode.action[[0, 0, 0, *range(1, 14)]])
    assert first["action_is_pad"].tolist() == [True, True] + [False] * 14

    last = data[len(data) - 1]
    episode = small_store.read_episode(keys[1])
    steps = [*range(17, 26), *[25] * 7]
    assert np.array_equal(last["action"].numpy(), episode.action[steps])
    assert np.array_equal(last["images"]["left_wrist"][-1].numpy(), episode.images["left_wrist"][19].transpose(2, 0, 1))


def test_state_preset_samples_carry_privileged_state_and_no_images(small_store):
    data = WindowDataset(small_store, load_policy_config("state"))
    sample = data[5]
    assert "images" not in sample and sample["privileged"].shape == (3, len(PRIVILEGED_NAMES))
    stats = data.stats()
    assert set(stats) == {"state", "action", "privileged"}
    every_action = np.concatenate([small_store.read(k, "action") for k in small_store.keys()])
    assert np.allclose(stats["action"].max, every_action.max(0))


def test_a_batch_of_windows_feeds_a_policy(small_store):
    from doorpass.policy import make_policy

    torch.manual_seed(0)
    config = _small_visual_config()
    data = WindowDataset(small_store, config)
    batch = next(iter(torch.utils.data.DataLoader(data, batch_size=4, shuffle=True)))
    policy = make_policy(config, data.stats())
    assert torch.isfinite(policy.compute_loss(batch))


def test_store_that_does_not_fit_the_config_is_refused(small_store, tmp_path):
    with pytest.raises(WindowError, match="48x64 images; the policy config expects 180x240"):
        WindowDataset(small_store, load_policy_config("paper"))
    with pytest.raises(WindowError, match="no successful episodes"):
        WindowDataset(small_store, load_policy_config("state"), keys=[])
    long = load_policy_config("state", ["params.horizon=64", "params.n_action_steps=8"])
    with pytest.raises(WindowError, match="long enough for one window of 64 steps"):
        WindowDataset(small_store, long)


def test_store_with_another_vector_layout_is_refused(tmp_path):
    from doorpass.layout import STATE_NAMES

    shifted = StoreShapes(image=(48, 64, 3), state_names=STATE_NAMES[1:] + STATE_NAMES[:1])
    store = EpisodeStore.open_for_writing(tmp_path / "s.zarr", shifted, "test")
    with pytest.raises(WindowError, match="lays out state as"):
        WindowDataset(store, load_policy_config("state"))
