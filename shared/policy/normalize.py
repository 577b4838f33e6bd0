"""Dataset statistics and the normalizer that keeps them inside a policy (as buffers).

Callers always pass real units (m, rad, m/s, 0..1 grippers); the policy normalizes its inputs and
un-normalizes its predicted actions itself, so the statistics travel with the weights.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

from doorpass.errors import DoorpassError

_MIN_HALF_RANGE = 1e-4
"""A feature whose (max - min) / 2 or std falls below this is treated as constant (scale 1)."""


class StatsError(DoorpassError):
    """Dataset statistics are missing a key, have the wrong size, or hold non-finite values."""


@dataclass(frozen=True)
class FeatureStats:
    """Per-dimension statistics of one feature (``state``, ``privileged`` or ``action``), real units."""

    min: tuple[float, ...]
    max: tuple[float, ...]
    mean: tuple[float, ...]
    std: tuple[float, ...]

    @classmethod
    def from_array(cls, values: np.ndarray) -> "FeatureStats":
        """Statistics over the rows of ``values`` (N, D)."""
        values = np.asarray(values, dtype=np.float64)
        if values.ndim != 2 or values.shape[0] == 0:
            raise StatsError(f"statistics need an (N, D) array with N > 0, got shape {values.shape}")
        if not np.isfinite(values).all():
            raise StatsError("statistics: the data holds NaN or infinite values")
        return cls(
            min=tuple(values.min(0).tolist()),
            max=tuple(values.max(0).tolist()),
            mean=tuple(values.mean(0).tolist()),
            std=tuple(values.std(0).tolist()),
        )

    @property
    def dim(self) -> int:
        return len(self.min)

    def to_json(self) -> dict[str, list[float]]:
        return {"min": list(self.min), "max": list(self.max), "mean": list(self.mean), "std": list(self.std)}

    @classmethod
    def from_json(cls, data: Mapping[str, list[float]]) -> "FeatureStats":
        try:
            return cls(**{k: tuple(float(v) for v in data[k]) for k in ("min", "max", "mean", "std")})
        except (KeyError, TypeError, ValueError) as error:
            raise StatsError(f"statistics entry is malformed ({error})") from None


DatasetStats = Mapping[str, FeatureStats]
"""Feature name (``state``, ``privileged``, ``action``) -> its statistics."""


def stats_to_json(stats: DatasetStats) -> dict[str, dict[str, list[float]]]:
    return {key: value.to_json() for key, value in stats.items()}


def stats_from_json(data: Mapping[str, Mapping[str, list[float]]]) -> dict[str, FeatureStats]:
    return {key: FeatureStats.from_json(value) for key, value in data.items()}


class Normalizer(nn.Module):
    """Affine maps ``x_n = (x - offset) / scale`` per feature, held as buffers (saved with the weights).

    ``min_max`` maps [min, max] to [-1, 1]; ``mean_std`` standardizes. Constant dimensions get scale 1.
    """

    def __init__(self, stats: DatasetStats, dims: Mapping[str, int], mode: str) -> None:
        super().__init__()
        self.keys = tuple(dims)
        for key, dim in dims.items():
            if key not in stats:
                raise StatsError(f"dataset statistics lack '{key}' (have: {', '.join(sorted(stats)) or 'none'})")
            feature = stats[key]
            if feature.dim != dim:
                raise StatsError(f"dataset statistics of '{key}' have {feature.dim} dims, the policy needs {dim}")
            values = {k: np.asarray(getattr(feature, k), dtype=np.float64) for k in ("min", "max", "mean", "std")}
            if not all(np.isfinite(v).all() for v in values.values()):
                raise StatsError(f"dataset statistics of '{key}' hold NaN or infinite values")
            if mode == "min_max":
                offset = (values["max"] + values["min"]) / 2
                scale = (values["max"] - values["min"]) / 2
            elif mode == "mean_std":
                offset, scale = values["mean"], values["std"]
            else:
                raise StatsError(f"unknown normalization mode '{mode}'")
            scale = np.where(scale < _MIN_HALF_RANGE, 1.0, scale)
            self.register_buffer(f"{key}_offset", torch.tensor(offset, dtype=torch.float32))
            self.register_buffer(f"{key}_scale", torch.tensor(scale, dtype=torch.float32))

    def normalize(self, key: str, x: Tensor) -> Tensor:
        """(..., D) real units -> (..., D) normalized."""
        return (x - getattr(self, f"{key}_offset")) / getattr(self, f"{key}_scale")

    def unnormalize(self, key: str, x: Tensor) -> Tensor:
        """(..., D) normalized -> (..., D) real units."""
        return x * getattr(self, f"{key}_scale") + getattr(self, f"{key}_offset")
