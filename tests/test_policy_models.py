"""The policy models: shapes, learning on a tiny batch, preprocessing, the FiLM split, bad input."""

from __future__ import annotations

import pytest
import torch
import torchvision
from safetensors.torch import save_file

from doorpass.errors import ConfigError
from doorpass.policy import (
    ACTPolicy,
    DiffusionPolicy,
    PolicyInputError,
    StatsError,
    load_policy_config,
    make_policy,
)
from doorpass.policy.config import ColorJitterConfig, EncoderConfig
from doorpass.policy.ema import EMA
from doorpass.policy.encoders import FramePreprocess, PretrainedWeightsError, jitter_colors
from doorpass.policy.noise_schedule import NoiseSchedule
from policy_inputs import random_batch, random_stats, tiny

torch.set_num_threads(1)

KINDS = ("diffusion", "state", "act", "act-state")


def _policy(kind: str, seed: int = 0):
    torch.manual_seed(seed)
    config = tiny(kind)
    return make_policy(config, random_stats(config))


@pytest.mark.parametrize("kind", KINDS)
def test_shapes_of_loss_chunk_and_action(kind):
    policy = _policy(kind)
    config = policy.config
    batch = random_batch(config, batch_size=3)
    loss = policy.compute_loss(batch)
    assert loss.shape == () and torch.isfinite(loss)
    loss.backward()
    assert all(p.grad is not None for p in policy.parameters() if p.requires_grad)
    policy.eval()
    assert policy.predict_chunk(batch).shape == (3, config.horizon, 17)


@pytest.mark.parametrize("preset", ["cpu-small", "state", "act-cpu-small"])
def test_cpu_presets_take_full_size_frames(preset):
    torch.manual_seed(0)
    config = load_policy_config(preset)
    policy = make_policy(config, random_stats(config)).eval()
    batch = random_batch(config, batch_size=1)
    assert policy.predict_chunk(batch).shape == (1, 16, 17)
    assert torch.isfinite(policy.train().compute_loss(batch))


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["paper", "act"])
def test_paper_sized_policies_run_on_180x240_frames_of_three_cameras(preset):
    torch.manual_seed(0)
    config = load_policy_config(preset)
    policy = make_policy(config, random_stats(config))
    batch = random_batch(config, batch_size=1)
    assert torch.isfinite(policy.compute_loss(batch))
    assert policy.eval().predict_chunk(batch).shape == (1, 16, 17)
    if preset == "paper":
        assert len(policy.obs_encoder.encoders) == 3
        assert policy.noise_net.down[0][0].film[1].in_features == 256 + 3 * (3 * 512 + 20)


@pytest.mark.parametrize("kind", KINDS)
def test_loss_falls_on_a_fixed_tiny_batch(kind):
    policy = _policy(kind)
    batch = random_batch(policy.config, batch_size=4)
    optimizer = torch.optim.AdamW(policy.parameters(), lr=2e-3)
    losses = []
    for _ in range(60):
        optimizer.zero_grad()
        torch.manual_seed(1)  # the same noise, denoising steps and crops each time: a fixed objective
        loss = policy.compute_loss(batch)
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert sum(losses[-10:]) / 10 < 0.5 * sum(losses[:5]) / 5


def test_random_crop_in_training_and_centre_crop_in_evaluation():
    preprocess = FramePreprocess(EncoderConfig(crop_shape=(4, 4)))
    frames = torch.arange(8 * 8, dtype=torch.uint8).view(1, 1, 8, 8).expand(16, 3, 8, 8).contiguous()
    centre = preprocess.eval()(frames)
    assert centre.shape == (16, 3, 4, 4)
    assert torch.equal(centre[0], centre[15])
    expected = (frames[0:1, :, 2:6, 2:6].float() / 255 - preprocess.mean) / preprocess.std
    assert torch.allclose(centre[:1], expected)
    torch.manual_seed(0)
    crops = preprocess.train()(frames)
    assert crops.shape == (16, 3, 4, 4)
    assert len({tuple(c[0, 0].tolist()) for c in crops}) > 1  # offsets differ between frames


def test_training_crops_one_offset_per_camera_per_window():
    """The T_o frames of one camera in one window share a crop; windows and cameras do not."""
    config = tiny("diffusion")
    policy = make_policy(config, random_stats(config)).train()
    seen: list[torch.Tensor] = []
    for module in policy.modules():
        if isinstance(module, FramePreprocess):
            module.register_forward_hook(lambda _module, _inputs, output: seen.append(output))
    # every frame the same ramp image, so a crop's top-left value tells its offset
    h, w = config.image_shape
    ramp = torch.arange(h * w, dtype=torch.int64).remainder(251).to(torch.uint8).view(1, 1, 1, h, w)
    batch = random_batch(config, batch_size=8)
    for camera in config.cameras:
        batch["images"][camera] = ramp.expand(8, config.n_obs_steps, 3, h, w).contiguous()
    torch.manual_seed(3)
    policy.compute_loss(batch)
    for crops in seen:  # (B * T_o, 3, h', w') of one camera
        corners = crops[:, 0, 0, 0].view(8, config.n_obs_steps)
        assert torch.all(corners == corners[:, :1]), "frames of one window were cropped differently"
        assert len(set(corners[:, 0].tolist())) > 1, "every window got the same crop"


def test_colour_jitter_in_training_only_one_draw_per_camera_window():
    jitter = ColorJitterConfig(brightness=0.4, contrast=0.4, saturation=0.4, hue=0.1)
    plain = FramePreprocess(EncoderConfig(crop_shape=None))
    jittered = FramePreprocess(EncoderConfig(crop_shape=None, color_jitter=jitter))
    torch.manual_seed(0)
    frame = torch.randint(40, 200, (1, 3, 6, 8), dtype=torch.uint8)
    frames = frame.expand(12, 3, 6, 8).contiguous()  # four windows of T_o = 3 identical frames
    assert torch.equal(jittered.eval()(frames), plain.eval()(frames))
    out = jittered.train()(frames, frames_per_crop=3).view(4, 3, 3, 6, 8)
    assert torch.equal(out, out[:, :1].expand_as(out)), "frames of one window were jittered differently"
    assert len({round(v, 5) for v in out[:, 0].mean((1, 2, 3)).tolist()}) == 4, "windows shared a draw"
    assert not torch.allclose(out[:, 0], plain(frames[:4]))


def test_hue_rotation_keeps_grey_and_brightness():
    torch.manual_seed(1)
    grey = torch.full((4, 3, 5, 5), 0.5)
    assert torch.allclose(jitter_colors(grey, ColorJitterConfig(hue=0.5)), grey, atol=1e-5)
    colours = 0.3 + 0.4 * torch.rand(4, 3, 5, 5)
    turned = jitter_colors(colours, ColorJitterConfig(hue=0.5))
    luma = torch.tensor([0.299, 0.587, 0.114]).view(1, 3, 1, 1)
    inside = ((turned > 0) & (turned < 1)).all(1, keepdim=True)  # pixels the clamp left alone
    assert torch.allclose((turned * luma).sum(1, keepdim=True)[inside], (colours * luma).sum(1, keepdim=True)[inside], atol=1e-4)
    assert not torch.allclose(turned, colours, atol=1e-2)


@pytest.mark.parametrize("override", ["hue=0.7", "brightness=-0.1", "saturation=1.5"])
def test_colour_jitter_out_of_range_is_refused_by_name(override):
    with pytest.raises(ConfigError, match=f"color_jitter.{override.split('=')[0]}"):
        load_policy_config("cpu-small", [f"params.encoder.color_jitter.{override}"])


def test_one_encoder_per_camera_unless_the_ablation_shares_one():
    separate = _policy("diffusion")
    assert set(separate.obs_encoder.encoders) == {"head", "left_wrist", "right_wrist"}
    config = load_policy_config("shared-encoder")
    assert config.encoder.share_across_cameras and not load_policy_config("paper").encoder.share_across_cameras
    from policy_inputs import SMALL_VISUAL

    shared_config = load_policy_config(
        "cpu-small", SMALL_VISUAL + ["params.down_dims=[16, 32]", "params.encoder.share_across_cameras=true"]
    )
    shared = make_policy(shared_config, random_stats(shared_config))
    assert list(shared.obs_encoder.encoders) == ["shared"]
    assert shared.obs_encoder.feature_dim == separate.obs_encoder.feature_dim == 3 * 16


def test_backbones_use_group_norm_from_scratch():
    config = load_policy_config("paper")
    from doorpass.policy.encoders import ResNet18Trunk

    trunk = ResNet18Trunk(pretrained=False, group_norm_groups=config.encoder.group_norm_groups)
    kinds = {type(m) for m in trunk.modules()}
    assert torch.nn.GroupNorm in kinds and torch.nn.BatchNorm2d not in kinds


@pytest.mark.parametrize("suffix", [".pth", ".safetensors"])
def test_imagenet_weights_load_from_a_local_torchvision_file(tmp_path, suffix):
    torch.manual_seed(3)
    reference = torchvision.models.resnet18(weights=None)
    path = tmp_path / f"resnet18{suffix}"
    state = {k: v.contiguous() for k, v in reference.state_dict().items()}
    torch.save(state, path) if suffix == ".pth" else save_file(state, str(path))
    config = load_policy_config(
        "paper",
        [f"params.encoder.pretrained_path={path}", "params.image_shape=[64, 64]", "params.encoder.crop_shape=[56, 56]",
         "params.down_dims=[16, 32]", "params.diffusion_step_embed_dim=16"],
    )
    policy = make_policy(config, random_stats(config))
    for camera in config.cameras:
        net = policy.obs_encoder.encoders[camera].backbone.trunk.net
        assert isinstance(net.bn1, torch.nn.BatchNorm2d)
        assert torch.equal(net.layer3[1].conv2.weight, reference.layer3[1].conv2.weight)
        assert torch.equal(net.bn1.running_var, reference.bn1.running_var)


def test_unusable_pretrained_files_are_refused_by_name(tmp_path):
    def config_for(path):
        overrides = [f"params.encoder.pretrained_path={path}", "params.image_shape=[64, 64]"]
        return load_policy_config("paper", overrides + ["params.encoder.crop_shape=null", "params.down_dims=[16, 32]"])

    with pytest.raises(PretrainedWeightsError, match="does not exist"):
        make_policy(c := config_for(tmp_path / "missing.pth"), random_stats(c))
    wrong = tmp_path / "wrong.safetensors"
    save_file({"conv1.weight": torch.zeros(3, 3)}, str(wrong))
    with pytest.raises(PretrainedWeightsError, match="does not hold ResNet-18 weights"):
        make_policy(c := config_for(wrong), random_stats(c))
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a state dict")
    with pytest.raises(PretrainedWeightsError, match="cannot read"):
        make_policy(c := config_for(garbage), random_stats(c))


def test_ddim_recovers_the_clean_chunk_when_the_noise_estimate_is_exact():
    schedule = NoiseSchedule(100, "cosine")
    assert schedule.ddim_steps(10) == [90, 80, 70, 60, 50, 40, 30, 20, 10, 0]
    assert schedule.ddim_steps(100) == list(range(99, -1, -1))
    assert len(schedule.ddim_steps(30)) == 30
    clean = torch.rand(2, 16, 17) * 1.8 - 0.9
    sample = torch.randn(2, 16, 17)
    steps = schedule.ddim_steps(10)
    for k, k_prev in zip(steps, steps[1:] + [-1]):
        a = schedule.alpha_bar[k]
        exact_noise = (sample - a.sqrt() * clean) / (1 - a).sqrt()
        sample = schedule.ddim_step(sample, exact_noise, k, k_prev, "epsilon", clip=True)
    assert torch.allclose(sample, clean, atol=1e-5)
    assert schedule.alpha_bar[0] > 0.999 and schedule.alpha_bar[-1] < 1e-5  # cosine: ~clean to ~noise
    with pytest.raises(ConfigError, match="DDIM steps"):
        schedule.ddim_steps(101)


def test_more_inference_steps_on_the_same_weights():
    policy = _policy("state").eval()
    batch = random_batch(policy.config)
    few = policy.predict_chunk(batch, torch.Generator().manual_seed(0), num_inference_steps=2)
    many = policy.predict_chunk(batch, torch.Generator().manual_seed(0), num_inference_steps=100)
    assert few.shape == many.shape and not torch.allclose(few, many)


def test_ema_warms_up_and_tracks_the_weights():
    model = torch.nn.Linear(2, 2)
    ema = EMA(model, power=0.75, max_decay=0.9999)
    assert ema.decay() == 0.0  # the first update copies
    with torch.no_grad():
        model.weight.fill_(1.0)
    ema.update(model)
    assert torch.equal(ema.model.weight, model.weight)
    with torch.no_grad():
        model.weight.fill_(2.0)
    decay = ema.decay()
    assert 0 < decay < 1
    ema.update(model)
    assert torch.allclose(ema.model.weight, torch.full((2, 2), decay * 1.0 + (1 - decay) * 2.0))
    ema.step = 10**9
    assert ema.decay() == 0.9999
    assert not any(p.requires_grad for p in ema.model.parameters())


def test_inputs_off_the_config_are_refused_by_name():
    policy = _policy("diffusion")
    good = random_batch(policy.config)
    cases = [
        ({**good, "state": good["state"][:, :2]}, "state: expected"),
        ({**good, "images": {k: v for k, v in good["images"].items() if k != "head"}}, "lack camera 'head'"),
        ({**good, "images": {k: v.float() for k, v in good["images"].items()}}, "uint8"),
        ({**good, "action": good["action"][:, :8]}, "action: expected"),
        ({k: v for k, v in good.items() if k != "images"}, "lacks 'images'"),
    ]
    for batch, message in cases:
        with pytest.raises(PolicyInputError, match=message):
            policy.compute_loss(batch)


def test_statistics_and_configs_that_cannot_work_are_refused():
    config = tiny("state")
    stats = random_stats(config)
    with pytest.raises(StatsError, match="lack 'privileged'"):
        DiffusionPolicy(config, {k: v for k, v in stats.items() if k != "privileged"})
    with pytest.raises(ConfigError, match="needs a ACTConfig"):
        ACTPolicy(config, stats)
    with pytest.raises(ConfigError, match="horizon"):
        load_policy_config("paper", ["params.horizon=8"])
    with pytest.raises(ConfigError, match="unknown camera 'tail'"):
        load_policy_config("paper", ["params.cameras=[tail]"])
    with pytest.raises(ConfigError, match="unknown config key 'policy.down_dim'"):
        load_policy_config("paper", ["params.down_dim=[8]"])


def test_parameter_counts_split_by_part_for_logging():
    policy = _policy("diffusion")
    counts = policy.parameter_counts()
    assert set(counts) == {"obs_encoder", "noise_net", "total", "trainable"}
    assert counts["obs_encoder"] + counts["noise_net"] == counts["total"] == counts["trainable"]
    assert counts["total"] == sum(p.numel() for p in policy.parameters())


def test_relative_positions_round_trip_and_leave_velocities_and_grippers_absolute(tmp_path):
    from dataclasses import replace

    from doorpass.data import EpisodeStore
    from doorpass.data.windows import WindowDataset
    from doorpass.layout import POSITION_ACTIONS, position_action_pairs
    from train_support import write_store

    config = replace(tiny("state"), relative_positions=True)
    store = EpisodeStore.open(write_store(tmp_path / "s.zarr", 2, steps=30))
    windows = WindowDataset(store, config)
    stats = windows.stats()
    policy = make_policy(config, stats).eval()
    sample = windows[5]
    action, state = sample["action"][None], sample["state"][None]
    normalized = policy.normalize_action(action, state)
    assert torch.allclose(policy.unnormalize_action(normalized, state), action, atol=1e-5)
    action_index, state_index = position_action_pairs()
    relative = action[0, :, list(action_index)] - state[0, -1, list(state_index)]
    # the learned targets of position entries are offsets from the current step, within the stats' range
    lo = torch.tensor(stats["action"].min)[list(action_index)]
    hi = torch.tensor(stats["action"].max)[list(action_index)]
    assert torch.all(relative >= lo - 1e-5) and torch.all(relative <= hi + 1e-5)
    absolute = [i for i in range(17) if i not in action_index]
    assert torch.allclose(normalized[0, :, absolute], policy.normalizer.normalize("action", action)[0, :, absolute])
    assert len(POSITION_ACTIONS) == 13


def test_spatial_softmax_finds_the_peak_of_each_keypoint_map():
    from doorpass.policy.encoders import SpatialSoftmax

    pool = SpatialSoftmax(channels=2, keypoints=2, height=5, width=9)
    with torch.no_grad():  # keypoint map i = channel i, sharpened
        pool.keypoints.weight.copy_(torch.eye(2).view(2, 2, 1, 1) * 50)
        pool.keypoints.bias.zero_()
    maps = torch.zeros(1, 2, 5, 9)
    maps[0, 0, 0, 0] = 1.0  # top left: (x, y) = (-1, -1)
    maps[0, 1, 2, 6] = 1.0  # row 2 of 0..4, column 6 of 0..8: (0.5, 0)
    keypoints = pool(maps)
    assert keypoints.shape == (1, 4)
    assert torch.allclose(keypoints, torch.tensor([[-1.0, -1.0, 0.5, 0.0]]), atol=1e-4)


def test_the_lerobot_preset_pools_keypoints_into_64_features_and_learns_through_them():
    from doorpass.policy.encoders import CameraEncoder, SpatialSoftmax

    config = load_policy_config("lerobot")
    assert config.down_dims == (512, 1024, 2048) and config.encoder.backbone == "resnet18"
    assert (config.encoder.spatial_softmax_keypoints, config.encoder.feature_dim) == (32, 64)
    torch.manual_seed(0)
    encoder = CameraEncoder(config.encoder, config.image_shape)  # ResNet-18 on 180x240 frames
    assert isinstance(encoder.pool, SpatialSoftmax) and encoder.pool.keypoints.out_channels == 32
    frames = torch.randint(0, 256, (2, 3, *config.image_shape), dtype=torch.uint8)
    features = encoder(frames, frames_per_crop=1)
    assert features.shape == (2, 64) and encoder.feature_dim == 64
    features.square().sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in encoder.parameters())


def test_a_keypoint_policy_trains_end_to_end():
    from policy_inputs import SMALL_VISUAL, TINY_UNET

    config = load_policy_config("cpu-small", SMALL_VISUAL + TINY_UNET + ["params.encoder.spatial_softmax_keypoints=4"])
    policy = make_policy(config, random_stats(config))
    assert policy.obs_encoder.feature_dim == 3 * 16  # 2 * 4 keypoint coordinates, projected to 16
    batch = random_batch(config, batch_size=2)
    policy.compute_loss(batch).backward()
    assert all(p.grad is not None for p in policy.parameters())
    assert policy.eval().predict_chunk(batch).shape == (2, config.horizon, 17)
    with pytest.raises(ConfigError, match="spatial_softmax_keypoints must be >= 1"):
        load_policy_config("cpu-small", ["params.encoder.spatial_softmax_keypoints=0"])
    with pytest.raises(ConfigError, match="ACT attends over the camera feature maps"):
        load_policy_config("act", ["params.encoder.spatial_softmax_keypoints=32"])
