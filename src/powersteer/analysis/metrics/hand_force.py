"""Hand force and effort: the force the law needs for a speed, apparent damping, force statistics, work."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from powersteer.analysis.metrics._signals import _norm_rows, _signal, _time

__all__ = ["ForceStats", "apparent_damping", "force_required_for_speed", "hand_force_stats", "hand_work"]


def force_required_for_speed(v: Any, alpha: float, eta: float) -> np.ndarray:
    """Hand force the deadband law needs for speed ``v``: F_req = η + |v|/α (lit. §3.1, derived from
    SPEC §3.6 eq. 10). With α = 0.0125, η = 0.95 N: 2.55 N at 0.02 m/s, 8.95 N at 0.1 m/s."""
    if alpha <= 0 or eta < 0:
        raise ValueError(f"alpha must be > 0 and eta >= 0 (got {alpha}, {eta})")
    return eta + np.abs(np.asarray(v, dtype=float)) / alpha


def apparent_damping(f: Any, v: Any, min_speed_mps: float) -> tuple[float, float]:
    """Fit |F| = F0 + B_app·|v| on samples moving faster than ``min_speed_mps``; returns (B_app, F0).

    B_app = dF/dv is the apparent damping, 1/α = 80 N·s/m for the seed's law (lit. §3.1); F0 is the
    apparent breakaway force (η for the deadband law). ``f``, ``v``: (N,) or (N, 3) per sample.
    """
    fm = _norm_rows(np.asarray(f, dtype=float))
    vm = _norm_rows(np.asarray(v, dtype=float))
    if fm.shape != vm.shape:
        raise ValueError(f"f and v must have one value per sample (got {fm.shape} and {vm.shape})")
    m = vm >= min_speed_mps
    if np.count_nonzero(m) < 2 or np.ptp(vm[m]) == 0:
        raise ValueError("apparent_damping: need at least 2 moving samples at different speeds")
    B, F0 = np.polyfit(vm[m], fm[m], 1)
    return float(B), float(F0)


@dataclass(frozen=True)
class ForceStats:
    mean: float  # (1/T) ∫ |F| dt
    rms: float  # sqrt((1/T) ∫ |F|² dt)
    peak: float  # max |F|
    p95: float  # 95th percentile of |F| over the samples
    impulse: float  # ∫ |F| dt, N·s


def hand_force_stats(t: Any, f: Any) -> ForceStats:
    """Mean, RMS, peak, 95th percentile and impulse of the hand-force magnitude (lit. §3.1):
    F̄ = (1/T)∫|F_h|dt, F_RMS = √((1/T)∫|F_h|²dt), F_peak = max|F_h|, I = ∫|F_h|dt (trapezoid rule)."""
    t = _time(t)
    fm = _norm_rows(_signal(f, t.size, "f"))
    T = t[-1] - t[0]
    imp = float(np.trapezoid(fm, t))
    return ForceStats(
        mean=imp / T,
        rms=float(math.sqrt(np.trapezoid(fm * fm, t) / T)),
        peak=float(fm.max()),
        p95=float(np.percentile(fm, 95.0)),
        impulse=imp,
    )


def hand_work(t: Any, f: Any, v: Any) -> tuple[float, float]:
    """Human effort (lit. §3.1): W_h = ∫|F_h·v| dt (J) and path length ∫|v| dt (m); W_h/length in J/m
    compares trials of different length. ``f``, ``v``: (N, 3) (or (N,) for one axis)."""
    t = _time(t)
    f = _signal(f, t.size, "f")
    v = _signal(v, t.size, "v")
    if f.shape != v.shape:
        raise ValueError(f"f {f.shape} and v {v.shape} must have the same shape")
    p = np.abs(f * v) if f.ndim == 1 else np.abs(np.sum(f * v, axis=1))
    return float(np.trapezoid(p, t)), float(np.trapezoid(_norm_rows(v), t))

