"""Loading a trained policy for inference (always its EMA weights, always in eval mode) and its predictor."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import torch

from doorpass.errors import ConfigError
from doorpass.policy.base import Policy
from doorpass.policy.checkpoint import CheckpointError, load_policy, read_policy_info
from doorpass.policy.config import PolicyConfig
from doorpass.policy.diffusion import DiffusionPolicy
from doorpass.runtime.cached import CachedTorchPredictor
from doorpass.runtime.deployment import deployment_config, is_deployment, read_deployment
from doorpass.runtime.predictor import ChunkPredictor, TorchPredictor


def inference_config(directory: str | os.PathLike[str], num_inference_steps: int | None = None) -> PolicyConfig:
    """The config checkpoint ``directory`` is run with: its own, with ``num_inference_steps`` DDIM
    steps instead of its own when given (diffusion only). Raises :class:`CheckpointError` naming
    what is wrong, without loading any weights."""
    info = read_policy_info(directory)
    if num_inference_steps is None:
        return info.config
    if not hasattr(info.config, "num_inference_steps"):
        raise CheckpointError(f"checkpoint {directory} holds a '{info.policy}' policy, which takes no denoising steps")
    try:
        return dataclasses.replace(info.config, num_inference_steps=num_inference_steps)
    except ConfigError as error:
        raise CheckpointError(f"checkpoint {directory}: {error}") from None


def load_for_inference(
    directory: str | os.PathLike[str],
    num_inference_steps: int | None = None,
    device: str | torch.device = "cpu",
) -> Policy:
    """The policy of checkpoint ``directory`` ready to act: EMA weights when it kept them, eval mode
    (centre crops, no dropout), gradients off; ``num_inference_steps`` as in :func:`inference_config`.
    """
    config = inference_config(directory, num_inference_steps)
    policy = load_policy(directory, expect=config, weights="ema", device=device)
    policy.requires_grad_(False)
    return policy.eval()


def load_predictor(
    directory: str | os.PathLike[str],
    num_inference_steps: int | None = None,
    device: str | torch.device = "cpu",
) -> ChunkPredictor:
    """The fastest exact torch predictor of checkpoint ``directory``: a diffusion policy gets
    :class:`CachedTorchPredictor` (each frame encoded at most once, FiLM split), any other policy (ACT)
    :class:`TorchPredictor`. Arguments as in :func:`load_for_inference`.

    A deployment artifact folder (``deployment.json``, :mod:`doorpass.runtime.deployment`) runs as
    it was exported, with the DDIM steps it was exported with (``num_inference_steps`` may only
    repeat them): ``fp32`` and ``int8`` get an
    :class:`doorpass.runtime.onnx_predictor.OnnxPredictor` (the CPU only), ``bf16`` and ``fp16`` a
    :class:`CachedTorchPredictor` in that precision on ``device`` (its denoising captured as a
    CUDA graph on a CUDA device).
    """
    if is_deployment(directory):
        deployment = read_deployment(directory)
        if deployment.runtime == "torch":
            deployment_config(directory, num_inference_steps)
            policy = load_for_inference(Path(directory) / str(deployment.checkpoint), None, device)
            return CachedTorchPredictor(policy, deployment.precision)
        from doorpass.runtime.onnx_predictor import load_onnx_predictor  # ONNX Runtime only when needed

        return load_onnx_predictor(directory, num_inference_steps, device)
    policy = load_for_inference(directory, num_inference_steps, device)
    if isinstance(policy, DiffusionPolicy):
        return CachedTorchPredictor(policy)
    return TorchPredictor(policy)
