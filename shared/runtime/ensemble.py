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

    def update(self, chunk: np.ndarray, advance: int = 1) -> np.ndarray:
        """Add this step's chunk (L, D_a), row 0 its action for now; return the (D_a,) ensembled
        action for now. ``advance``: control steps since the previous chunk (more than 1 where a
        served robot's steps went unpredicted; the predictions for those steps are dropped). Every
        chunk must have the same L."""
        if advance < 1:
            raise ValueError(f"advance must be at least 1 step, got {advance}")
        chunk = np.asarray(chunk, dtype=np.float32)
        ones = np.ones(len(chunk), np.float32)
        if self._mean is None or advance >= len(chunk):
            mean, weight_sum, count = chunk, ones, ones
        else:
            skipped = advance - 1
            held, held_sum, held_count = self._mean[skipped:], self._weight_sum[skipped:], self._count[skipped:]
            n = len(held)  # steps this chunk shares with the earlier ones
            weight = np.exp(-self.coeff * held_count).astype(np.float32)
            total = held_sum + weight
            overlap = (held * held_sum[:, None] + chunk[:n] * weight[:, None]) / total[:, None]
            mean = np.concatenate([overlap, chunk[n:]])
            weight_sum = np.concatenate([total, ones[n:]])
            count = np.concatenate([held_count + 1, ones[n:]])
        self._mean, self._weight_sum, self._count = mean[1:], weight_sum[1:], count[1:]
        return mean[0]

    def ahead(self) -> np.ndarray:
        """(L - 1, D_a) the averages so far for the steps after the newest chunk's (each still
        without the chunks of those steps)."""
        if self._mean is None:
            raise ValueError("the ensemble holds no chunk yet")
        return self._mean.copy()
