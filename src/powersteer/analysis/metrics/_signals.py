"""Input checks, uniform grids and windows shared by the metric families."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["resample", "speed_of"]


def _time(t: Any, name: str = "t") -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"{name} must be a 1-D time vector with at least 2 samples (got shape {t.shape})")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{name} contains NaN/inf; drop those samples first")
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"{name} must be strictly increasing; sort it and drop duplicate times first")
    return t


def _signal(x: Any, n: int, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim not in (1, 2) or x.shape[0] != n:
        raise ValueError(f"{name} must have one row per time sample ({n}); got shape {x.shape}")
    return x


def _norm_rows(x: np.ndarray) -> np.ndarray:
    """|x| per sample: abs for 1-D, the Euclidean norm of each row for 2-D."""
    return np.abs(x) if x.ndim == 1 else np.sqrt(np.sum(x * x, axis=1))


def _regular(t: np.ndarray, *xs: np.ndarray) -> tuple[np.ndarray, float, list[np.ndarray]]:
    """Return (grid, fs, signals on it): ``t`` itself if uniform to 0.1 %, else a uniform grid at the
    median step with the signals linearly interpolated."""
    dt = np.diff(t)
    step = float(np.median(dt))
    if np.max(np.abs(dt - step)) <= 1e-3 * step:
        return t, 1.0 / step, list(xs)
    n = int(math.floor((t[-1] - t[0]) / step)) + 1
    grid = t[0] + step * np.arange(n)
    return grid, 1.0 / step, [resample(t, x, grid) for x in xs]


def resample(t: Any, x: Any, t_new: Any) -> np.ndarray:
    """Linear interpolation of ``x(t)`` (1-D or rows) onto ``t_new`` (held at the ends)."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    t_new = np.asarray(t_new, dtype=float)
    if x.ndim == 1:
        return np.interp(t_new, t, x)
    return np.column_stack([np.interp(t_new, t, x[:, j]) for j in range(x.shape[1])])


def _mask_window(t: np.ndarray, window: tuple[float, float] | None) -> np.ndarray:
    if window is None:
        return np.ones(t.shape, dtype=bool)
    t0, t1 = window
    if not t1 > t0:
        raise ValueError(f"window ({t0}, {t1}) must have t1 > t0")
    return (t >= t0) & (t <= t1)


def speed_of(v: Any) -> np.ndarray:
    """Speed profile s = |v|: 1-D input is taken as a speed (abs); rows use the norm of columns 0..2."""
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:
        return np.abs(v)
    return np.sqrt(np.sum(v[:, :3] ** 2, axis=1))

