"""Inputs for the policy tests: small configs, statistics and batches of the documented format."""

from __future__ import annotations

import numpy as np
import torch

from doorpass.data.synthetic import synthetic_episode
from doorpass.layout import PRIVILEGED_NAMES
from doorpass.data.windows import WindowLayout
from doorpass.policy import FeatureStats, PolicyConfig, load_policy_config

SMALL_VISUAL = [
    "params.image_shape=[24, 32]",
    "params.encoder.resize_shape=null",
    "params.encoder.crop_shape=[20, 28]",
    "params.encoder.convnet_channels=[8, 16]",
    "params.encoder.group_norm_groups=4",
    "params.encoder.feature_dim=16",
]
"""Overrides that shrink a ``cpu-small``-like preset to 24x32 frames for fast tests."""
TINY_UNET = ["params.down_dims=[16, 32]", "params.diffusion_step_embed_dim=16"]
TINY_TRANSFORMER = ["params.dim_model=32", "params.dim_feedforward=64"]


def tiny(preset: str) -> PolicyConfig:
    """A very small config of ``preset``'s kind: ``diffusion`` (visual), ``state``, ``state-epsilon``
    (the paper's noise prediction), ``act`` or ``act-state``."""
    if preset == "diffusion":
        return load_policy_config("cpu-small", SMALL_VISUAL + TINY_UNET)
    if preset == "state":
        return load_policy_config("state", TINY_UNET)
    if preset == "state-epsilon":
        return load_policy_config("state", TINY_UNET + ["params.prediction_type=epsilon"])
    if preset == "act":
        return load_policy_config("act-cpu-small", SMALL_VISUAL[:-1] + TINY_TRANSFORMER)
    if preset == "act-state":
        state_only = ["params.cameras=[]", "params.use_privileged=true"]
        return load_policy_config("act-cpu-small", state_only + TINY_TRANSFORMER)
    raise ValueError(preset)


def random_stats(config: PolicyConfig, seed: int = 0) -> dict[str, FeatureStats]:
    rng = np.random.default_rng(seed)
    dims = {"state": config.state_dim, "action": config.action_dim}
    if config.use_privileged:
        dims["privileged"] = config.privileged_dim
    return {key: FeatureStats.from_array(rng.normal(size=(50, dim)) * 0.5) for key, dim in dims.items()}


def random_batch(config: PolicyConfig, batch_size: int = 2, seed: int = 0) -> dict[str, object]:
    """A training batch of the documented shapes (real units), drawn from ``seed``."""
    g = torch.Generator().manual_seed(seed)
    b, t_o, t_p = batch_size, config.n_obs_steps, config.horizon
    batch: dict[str, object] = {
        "state": torch.randn(b, t_o, config.state_dim, generator=g) * 0.5,
        "action": torch.randn(b, t_p, config.action_dim, generator=g) * 0.5,
        "action_is_pad": torch.zeros(b, t_p, dtype=torch.bool),
    }
    if config.use_privileged:
        batch["privileged"] = torch.randn(b, t_o, config.privileged_dim, generator=g) * 0.5
    if config.cameras:
        batch["images"] = {
            camera: torch.randint(0, 256, (b, t_o, 3, *config.image_shape), generator=g, dtype=torch.uint8)
            for camera in config.cameras
        }
    return batch


def episode_batch(config: PolicyConfig, steps: int = 48) -> tuple[dict[str, object], dict[str, FeatureStats]]:
    """Every window of one structured synthetic episode (smooth state, action and privileged
    trajectories, flat-shaded frames) as one batch, and that episode's statistics."""
    episode = synthetic_episode(0, 0, steps=steps, image_size=tuple(config.image_shape))
    layout = WindowLayout.of(config)
    windows = [layout.steps(int(start), episode.steps) for start in layout.starts(episode.steps)]
    steps_of = np.stack([w[0] for w in windows])
    observed = steps_of[:, : config.n_obs_steps]
    batch: dict[str, object] = {
        "state": torch.from_numpy(episode.state[observed]),
        "action": torch.from_numpy(episode.action[steps_of]),
        "action_is_pad": torch.from_numpy(np.stack([w[1] for w in windows])),
    }
    if config.use_privileged:
        batch["privileged"] = torch.from_numpy(episode.privileged[observed])
    if config.cameras:
        batch["images"] = {
            camera: torch.from_numpy(episode.images[camera][observed]).permute(0, 1, 4, 2, 3).contiguous()
            for camera in config.cameras
        }
    stats = {key: FeatureStats.from_array(getattr(episode, key)) for key in ("state", "action", "privileged")}
    return batch, stats


def random_observations(config: PolicyConfig, steps: int, seed: int) -> list[dict[str, object]]:
    """``steps`` observations as :func:`doorpass.runtime.policy_observation` builds them (state and
    privileged drawn around 0, random uint8 frames), drawn from ``seed``."""
    g = torch.Generator().manual_seed(seed)
    episode = []
    for _ in range(steps):
        obs: dict[str, object] = {"state": torch.randn(20, generator=g) * 0.5}
        if config.use_privileged:
            obs["privileged"] = torch.randn(len(PRIVILEGED_NAMES), generator=g) * 0.5
        if config.cameras:
            shape = (3, *config.image_shape)
            obs["images"] = {c: torch.randint(0, 256, shape, generator=g, dtype=torch.uint8) for c in config.cameras}
        episode.append(obs)
    return episode
