"""An exponential moving average of a policy's weights, used for evaluation and export."""

from __future__ import annotations

import copy

import torch
from torch import nn


class EMA:
    """Keeps ``model`` (a frozen copy in eval mode) as the moving average of a training model.

    The decay warms up as 1 - (1 + step)^-power (power 0.75: ~0.999 after 10k steps), capped at
    ``max_decay``, so early averages do not cling to the random initialization.
    """

    def __init__(self, model: nn.Module, power: float = 0.75, max_decay: float = 0.9999) -> None:
        self.model = copy.deepcopy(model).eval().requires_grad_(False)
        self.power = power
        self.max_decay = max_decay
        self.step = 0

    def decay(self) -> float:
        """Weight of the old average at the current step."""
        return min(max(1.0 - (1.0 + self.step) ** -self.power, 0.0), self.max_decay)

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        """Move the average toward ``model``'s current weights; buffers are copied."""
        decay = self.decay()
        for average, current in zip(self.model.parameters(), model.parameters(), strict=True):
            average.lerp_(current.detach(), 1.0 - decay)
        for average, current in zip(self.model.buffers(), model.buffers(), strict=True):
            average.copy_(current)
        self.step += 1
