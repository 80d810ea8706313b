"""Static noise: the sensor's max |x − mean| and σ over a still window, and the bench's noise reduction."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["NoiseStats", "noise_reduction", "static_noise"]


@dataclass(frozen=True)
class NoiseStats:
    mean: np.ndarray  # per axis
    std: np.ndarray  # sigma per axis (ddof = 1)
    max_abs: np.ndarray  # max |x - mean| per axis


def static_noise(x: Any) -> NoiseStats:
    """Static noise per axis (SPEC §5, seed Fig. 18): ``max |x − mean(x)|`` and σ over a still window.

    ``x``: (N,) or (N, k) samples taken while nothing moves and nobody touches the tool.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim not in (1, 2) or x.shape[0] < 2:
        raise ValueError(f"static_noise needs at least 2 samples (got shape {x.shape})")
    mean = x.mean(axis=0)
    return NoiseStats(
        mean=np.atleast_1d(mean),
        std=np.atleast_1d(x.std(axis=0, ddof=1)),
        max_abs=np.atleast_1d(np.max(np.abs(x - mean), axis=0)),
    )


def noise_reduction(raw_max_abs: Any, filtered_max_abs: Any) -> float | None:
    """The smallest over the axes of raw / filtered static max |noise| (the bench's target number, issue 6);
    axes whose filtered noise is exactly zero are skipped; None without the numbers."""
    if not raw_max_abs or not filtered_max_abs:
        return None
    ratios = [float(r) / float(f) for r, f in zip(raw_max_abs, filtered_max_abs, strict=True) if f > 0]
    return min(ratios) if ratios else None

