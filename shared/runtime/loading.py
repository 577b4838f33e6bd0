"""Loading a trained policy for inference: always its EMA weights, always in eval mode."""

from __future__ import annotations

import dataclasses
import os

import torch

from doorpass.errors import ConfigError
from doorpass.policy.base import Policy
from doorpass.policy.checkpoint import CheckpointError, load_policy, read_policy_info


def load_for_inference(
    directory: str | os.PathLike[str],
    num_inference_steps: int | None = None,
    device: str | torch.device = "cpu",
) -> Policy:
    """The policy of checkpoint ``directory`` ready to act: EMA weights when it kept them, eval mode
    (centre crops, no dropout), gradients off.

    ``num_inference_steps``: DDIM steps to sample with instead of the checkpoint's (diffusion only).
    Raises :class:`doorpass.policy.checkpoint.CheckpointError` naming what is wrong.
    """
    info = read_policy_info(directory)
    config = info.config
    if num_inference_steps is not None:
        if not hasattr(config, "num_inference_steps"):
            raise CheckpointError(f"checkpoint {directory} holds a '{info.policy}' policy, which takes no denoising steps")
        try:
            config = dataclasses.replace(config, num_inference_steps=num_inference_steps)
        except ConfigError as error:
            raise CheckpointError(f"checkpoint {directory}: {error}") from None
    policy = load_policy(directory, expect=config, weights="ema", device=device)
    policy.requires_grad_(False)
    return policy.eval()
