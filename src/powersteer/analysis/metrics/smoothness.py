"""Smoothness and tracking of a movement: SPARC, LDLJ and the velocity tracking error."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from powersteer.analysis.metrics._signals import _regular, _signal, _time, speed_of

__all__ = ["ldlj", "sparc", "tracking_error"]


def sparc(
    t: Any, speed: Any, *, fc_hz: float = 10.0, amp_threshold: float = 0.05, pad_level: int = 4
) -> float:
    """Spectral arc length of a speed profile (Balasubramanian et al., JNER 2015, 12:112; lit. §3.2).

    V̂(f) = |FFT(s)|/max|FFT(s)| with zero padding to 2^(ceil(log2 N) + pad_level) points; keep
    f ≤ fc, then the band from the first to the last frequency with V̂ ≥ amp_threshold; SPARC =
    −Σ √((Δf/(f_end − f_start))² + (ΔV̂)²). Negative; closer to 0 is smoother. Defaults are the
    paper's (fc = 10 Hz, 0.05, 4); :class:`AnalysisConfig` holds the values :func:`summarize` uses.
    """
    t = _time(t)
    _grid, fs, (s,) = _regular(t, speed_of(_signal(speed, t.size, "speed")))
    n = s.size
    nfft = int(2 ** (math.ceil(math.log2(n)) + pad_level))
    mag = np.abs(np.fft.rfft(s, nfft))
    if mag.max() == 0.0:
        raise ValueError("sparc: the speed profile is all zeros")
    mag = mag / mag.max()
    f = np.arange(mag.size) * fs / nfft
    keep = f <= fc_hz
    f, mag = f[keep], mag[keep]
    band = np.flatnonzero(mag >= amp_threshold)
    lo, hi = band[0], band[-1]
    if hi == lo:
        return 0.0
    f, mag = f[lo : hi + 1], mag[lo : hi + 1]
    return float(-np.sum(np.sqrt((np.diff(f) / (f[-1] - f[0])) ** 2 + np.diff(mag) ** 2)))


def ldlj(t: Any, speed: Any) -> float:
    """Log dimensionless jerk of a speed profile (Hogan & Sternad 2009; speed form as in Balasubramanian
    2015's code; lit. §3.2): DJ = −(T³/s_peak²)·∫(d²s/dt²)² dt, LDLJ = −ln|DJ|. A minimum-jerk movement
    gives −ln(204.8) ≈ −5.32 whatever its distance and duration. More negative = less smooth.
    (d²s/dt² by central second differences on a uniform grid.)"""
    t = _time(t)
    grid, fs, (s,) = _regular(t, speed_of(_signal(speed, t.size, "speed")))
    if s.size < 5:
        raise ValueError("ldlj needs at least 5 samples")
    peak = float(np.max(s))
    if peak == 0.0:
        raise ValueError("ldlj: the speed profile is all zeros")
    T = grid[-1] - grid[0]
    acc2 = (s[2:] - 2.0 * s[1:-1] + s[:-2]) * fs * fs
    # each interior sample stands for one step; the two end half-steps take their neighbour's value
    sq = acc2 * acc2
    integral = float(np.sum(sq) + 0.5 * (sq[0] + sq[-1])) / fs
    dj = -(T**3 / peak**2) * integral
    return float(-math.log(abs(dj)))


def tracking_error(t: Any, v_cmd: Any, v_meas: Any) -> tuple[float, float]:
    """Velocity tracking error e = v_c − v_meas (lit. §3.3): (RMS over time, max) of |e| (m/s for
    linear rows; the first 3 columns of 6-D twists)."""
    t = _time(t)
    vc = _signal(v_cmd, t.size, "v_cmd")
    vm = _signal(v_meas, t.size, "v_meas")
    if vc.shape != vm.shape:
        raise ValueError(f"v_cmd {vc.shape} and v_meas {vm.shape} must have the same shape")
    e = speed_of(vc - vm)
    T = t[-1] - t[0]
    return float(math.sqrt(np.trapezoid(e * e, t) / T)), float(e.max())

