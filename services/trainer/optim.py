"""AdamW with linear warmup then cosine decay of the learning rate, per optimizer step."""

from __future__ import annotations

import math
from collections.abc import Iterable

import torch
from torch import nn


def build_optimizer(params: Iterable[nn.Parameter], lr: float, betas: tuple[float, float], weight_decay: float):
    """AdamW over the trainable ``params``."""
    return torch.optim.AdamW([p for p in params if p.requires_grad], lr=lr, betas=betas, weight_decay=weight_decay)


def warmup_cosine(warmup_steps: int, total_steps: int, final_fraction: float):
    """Multiplier of the base learning rate at step s: s / warmup rising to 1, then a half cosine
    from 1 down to ``final_fraction`` at ``total_steps``."""

    def factor(step: int) -> float:
        if warmup_steps > 0 and step < warmup_steps:
            return (step + 1) / warmup_steps
        span = max(1, total_steps - warmup_steps)
        progress = min(1.0, (step - warmup_steps) / span)
        return final_fraction + (1 - final_fraction) * 0.5 * (1 + math.cos(math.pi * progress))

    return factor


def build_scheduler(optimizer, warmup_steps: int, total_steps: int, final_fraction: float):
    """A ``LambdaLR`` stepping :func:`warmup_cosine`; its state (the step) is saved with checkpoints."""
    return torch.optim.lr_scheduler.LambdaLR(optimizer, warmup_cosine(warmup_steps, total_steps, final_fraction))
