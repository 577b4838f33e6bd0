"""ACT's temporal ensembling: a chunk every control step, the overlapping predictions for now averaged."""

from __future__ import annotations

import numpy as np


class TemporalEnsemble:
    """Running weighted mean of every chunk's prediction for each coming step.

    The chunk predicted i-th oldest among those that cover a step gets weight exp(-coeff * i)
    (i = 0 the oldest, so older predictions weigh more for coeff > 0, as in ACT).

    Args:
        coeff: the exponent's rate (``ACTConfig.temporal_ensemble_coeff``), 1 / chunk.
    """

    def __init__(self, coeff: float) -> None:
        self.coeff = coeff
        self._mean: np.ndarray | None = None
        """(L - 1, D_a) ensembled actions for the steps after now."""
        self._weight_sum = np.zeros(0, np.float32)
        self._count = np.zeros(0, np.float32)
        """(L - 1,) predictions already averaged into each coming step."""

    def reset(self) -> None:
        """Forget every earlier chunk (an episode starts)."""
        self._mean = None
        self._weight_sum = np.zeros(0, np.float32)
        self._count = np.zeros(0, np.float32)

    def update(self, chunk: np.ndarray) -> np.ndarray:
        """Add this step's chunk (L, D_a), row 0 its action for now; return the (D_a,) ensembled
        action for now. Every chunk must have the same L."""
        chunk = np.asarray(chunk, dtype=np.float32)
        ones = np.ones(len(chunk), np.float32)
        if self._mean is None:
            mean, weight_sum, count = chunk, ones, ones
        else:
            weight = np.exp(-self.coeff * self._count).astype(np.float32)
            total = self._weight_sum + weight
            overlap = (self._mean * self._weight_sum[:, None] + chunk[:-1] * weight[:, None]) / total[:, None]
            mean = np.concatenate([overlap, chunk[-1:]])
            weight_sum = np.concatenate([total, ones[:1]])
            count = np.concatenate([self._count + 1, ones[:1]])
        self._mean, self._weight_sum, self._count = mean[1:], weight_sum[1:], count[1:]
        return mean[0]
