"""Numbers written into MJCF attribute text, the one format every model-building module uses."""

from __future__ import annotations

from collections.abc import Iterable


def numbers(values: Iterable[float]) -> str:
    """Space-separated values to 6 significant digits, for MJCF vectors (``pos``, ``size``, ``rgba``)."""
    return " ".join(f"{v:.6g}" for v in values)
