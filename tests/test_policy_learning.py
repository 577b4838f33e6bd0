"""Learning checks on one structured synthetic episode (smooth trajectories, as the expert's are)."""

from __future__ import annotations

import torch

from doorpass.policy import FeatureStats, load_policy_config, make_policy
from policy_inputs import SMALL_VISUAL, episode_batch

torch.set_num_threads(1)


def _train(policy, batch, steps: int, lr: float) -> None:
    optimizer = torch.optim.AdamW(policy.parameters(), lr=lr)
    policy.train()
    for _ in range(steps):
        optimizer.zero_grad()
        policy.compute_loss(batch).backward()
        optimizer.step()
    policy.eval()


def _executed_error(policy, batch, stats) -> torch.Tensor:
    """|predicted - expert| over the T_a executed actions of every window, as a fraction of each
    action's range in the episode."""
    config = policy.config
    executed = slice(config.current_index, config.current_index + config.n_action_steps)
    chunk = policy.predict_chunk(batch, generator=torch.Generator().manual_seed(0))
    span = torch.tensor(stats["action"].max) - torch.tensor(stats["action"].min)
    return (chunk[:, executed] - batch["action"][:, executed]).abs() / span


def test_act_overfits_one_episode_to_near_zero_action_error():
    config = load_policy_config(
        "act-cpu-small", ["params.cameras=[]", "params.use_privileged=true", "params.dropout=0.0"]
    )
    batch, stats = episode_batch(config)
    torch.manual_seed(0)
    policy = make_policy(config, stats)
    before = _executed_error(policy, batch, stats).mean()
    _train(policy, batch, steps=200, lr=1e-3)
    error = _executed_error(policy, batch, stats)
    assert before > 0.1
    assert error.mean() < 0.02 and error.max() < 0.1


def test_state_diffusion_overfits_one_episode_to_near_zero_action_error_with_ddim_sampling():
    config = load_policy_config("state", ["params.down_dims=[32, 64]", "params.diffusion_step_embed_dim=32"])
    batch, stats = episode_batch(config)
    torch.manual_seed(0)
    policy = make_policy(config, stats)
    _train(policy, batch, steps=200, lr=1e-3)
    error = _executed_error(policy, batch, stats)
    assert error.mean() < 0.02 and error.max() < 0.1


def test_visual_diffusion_learns_the_episode_from_the_camera_frames_alone():
    """State held constant: only the three cameras (the synthetic door slides across the frames as
    the episode advances) tell the policy where in the episode it is; random crops in training."""
    config = load_policy_config(
        "cpu-small", SMALL_VISUAL + ["params.down_dims=[32, 64]", "params.diffusion_step_embed_dim=32"]
    )
    batch, stats = episode_batch(config)
    batch["state"] = torch.zeros_like(batch["state"])
    stats["state"] = FeatureStats.from_array(batch["state"].flatten(0, 1).numpy())
    torch.manual_seed(0)
    policy = make_policy(config, stats)
    before = _executed_error(policy, batch, stats).mean()
    _train(policy, batch, steps=250, lr=1e-3)  # one crop per window: a little more augmentation to fit
    error = _executed_error(policy, batch, stats).mean()
    assert error < 0.1 < before


def test_epsilon_prediction_learns_the_episode_conditioned_on_the_observations():
    """The paper's objective: the denoiser's one-step estimate of the clean chunk from half-noised
    actions (k = K / 2) must come from the observations; after a short training it is at least
    twice as good as at the start. (DDIM samples of an epsilon model need thousands of steps more to
    become precise, which is why the CPU presets predict the clean chunk.)"""
    config = load_policy_config(
        "state", ["params.down_dims=[32, 64]", "params.diffusion_step_embed_dim=32", "params.prediction_type=epsilon"]
    )
    batch, stats = episode_batch(config)
    torch.manual_seed(0)
    policy = make_policy(config, stats)

    def one_step_error() -> float:
        with torch.no_grad():
            clean = policy.normalizer.normalize("action", batch["action"])
            noise = torch.randn(clean.shape, generator=torch.Generator().manual_seed(1))
            k = torch.full((clean.shape[0],), config.num_train_timesteps // 2)
            noisy = policy.schedule.add_noise(clean, noise, k)
            noise_pred = policy.noise_net(noisy, k, policy.encode_observations(batch))
            a = policy.schedule.alpha_bar[k[0]]
            estimate = (noisy - (1 - a).sqrt() * noise_pred) / a.sqrt()
            return (estimate - clean).abs().mean().item()

    before = one_step_error()
    _train(policy, batch, steps=250, lr=1e-3)
    assert one_step_error() < 0.5 * before
