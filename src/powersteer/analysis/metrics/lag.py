"""Lag and filter response: the delay of one signal behind another, and a filter's gain, phase and group delay."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal as sps

from powersteer.analysis.metrics._signals import _signal, _time, resample

__all__ = ["FrequencyResponse", "frequency_response", "xcorr_lag"]


def xcorr_lag(t_ref: Any, ref: Any, t_sig: Any, sig: Any, max_lag_s: float, dt: float | None = None) -> float:
    """Delay of ``sig`` behind ``ref`` (s; positive = ``sig`` lags) by normalised cross-correlation (lit. §3.3).

    Both signals go on one uniform grid (step ``dt``, default the finer of the two median steps) over
    their common time span. The reference is held to one fixed window W in the middle of the grid, so
    every candidate lag τ sums over the same reference samples, and each sum is normalised by the
    energy of the signal segment it meets (a Pearson correlation per lag; means removed per window
    and segment, so an offset or a drift does not move the peak):

        ρ(τ) = Σ_j Σ_{n∈W} r̃_j(n)·s̃_j(n + τ) / sqrt(Σ_j Σ_{n∈W} s̃_j(n + τ)²)

    (columns j of 2-D signals summed: one lag for a force vector). By Cauchy–Schwarz ρ peaks where the
    shifted signal is proportional to the reference, so a pure delay is found without the pull toward
    zero lag that an un-normalised correlation over a shrinking overlap has on slow signals (its
    triangular overlap weight), and without a pull toward louder parts of a signal whose amplitude
    ramps. The search runs over lags up to ±2·``max_lag_s``, so a delay beyond ±``max_lag_s`` is
    recognised as such: NaN is returned when the highest peak lies outside ±``max_lag_s`` (so a
    periodic signal needs a period above 2·``max_lag_s``, or its next peak competes). The peak is
    refined to a fraction of a step by a parabola through the three samples around it.
    """
    t_ref, t_sig = _time(t_ref, "t_ref"), _time(t_sig, "t_sig")
    ref = _signal(ref, t_ref.size, "ref")
    sig = _signal(sig, t_sig.size, "sig")
    if ref.ndim != sig.ndim or (ref.ndim == 2 and ref.shape[1] != sig.shape[1]):
        raise ValueError(f"ref {ref.shape} and sig {sig.shape} must have the same number of columns")
    if max_lag_s <= 0:
        raise ValueError(f"max_lag_s must be > 0 (got {max_lag_s})")
    step = dt if dt is not None else min(float(np.median(np.diff(t_ref))), float(np.median(np.diff(t_sig))))
    t0, t1 = max(t_ref[0], t_sig[0]), min(t_ref[-1], t_sig[-1])
    n = int(math.floor((t1 - t0) / step)) + 1
    k_max = int(math.ceil(max_lag_s / step))
    k = 2 * k_max + 1  # the search range (steps); the reference window W = [k, n - k)
    if t1 <= t0 or n < 3 * k:
        raise ValueError(
            f"xcorr_lag: the common time span ({max(t1 - t0, 0.0):.3f} s) is too short for a "
            f"±{max_lag_s} s lag search (it needs at least 6 × max_lag_s); record longer or lower max_lag_s"
        )
    grid = t0 + step * np.arange(n)
    a = resample(t_ref, ref, grid)
    b = resample(t_sig, sig, grid)
    if a.ndim == 1:
        a, b = a[:, None], b[:, None]
    m = n - 2 * k
    dot = np.zeros(2 * k + 1)
    energy = np.zeros(2 * k + 1)
    for j in range(a.shape[1]):
        aw = a[k : n - k, j] - np.mean(a[k : n - k, j])
        bj = b[:, j] - np.mean(b[:, j])  # (numerics only: each segment's own mean is removed below)
        # dot[i] = Σ_{w<m} aw[w] · b[i + w], i.e. the lag τ = i − k (Σ aw = 0: the segment's mean drops out)
        dot += sps.correlate(bj, aw, mode="valid", method="fft")
        c1 = np.concatenate(([0.0], np.cumsum(bj)))
        c2 = np.concatenate(([0.0], np.cumsum(bj * bj)))
        seg_sum = c1[m : m + 2 * k + 1] - c1[: 2 * k + 1]
        energy += c2[m : m + 2 * k + 1] - c2[: 2 * k + 1] - seg_sum * seg_sum / m
    if not np.all(energy > 0.0):
        return float("nan")  # a constant signal has no lag
    r = dot / np.sqrt(energy)
    i = int(np.argmax(r))
    if abs(i - k) > k_max or i == 0 or i == r.size - 1:
        return float("nan")
    y0, y1, y2 = r[i - 1], r[i], r[i + 1]
    den = y0 - 2.0 * y1 + y2
    frac = 0.5 * (y0 - y2) / den if den != 0.0 else 0.0
    return float((i - k + frac) * step)


@dataclass(frozen=True)
class FrequencyResponse:
    freqs_hz: np.ndarray
    gain: np.ndarray  # |H|
    phase_rad: np.ndarray  # unwrapped arg H
    group_delay_s: np.ndarray  # −dφ/dω

    def peak(self) -> tuple[float, float]:
        """(frequency, gain) of the largest gain (the CA Kalman filter's peak lies above 1, lit. §3.3)."""
        i = int(np.argmax(self.gain))
        return float(self.freqs_hz[i]), float(self.gain[i])


def frequency_response(
    system: tuple[Any, Any] | Callable[[np.ndarray], np.ndarray],
    freqs_hz: Any,
    fs: float,
    *,
    settle_s: float = 2.0,
    periods: int = 20,
) -> FrequencyResponse:
    """Gain, phase and group delay of a discrete filter at ``freqs_hz`` (lit. §3.3).

    ``system`` is either ``(b, a)`` (transfer-function coefficients at sample rate ``fs``:
    H = B(e^{jω/fs})/A(e^{jω/fs}), group delay from scipy's exact formula) or a function that
    filters a whole signal sampled at ``fs`` (``y = f(x)``, e.g. a wrapped Kalman filter). A
    function is measured with one sine per frequency: run ``settle_s`` plus ``periods`` periods,
    and fit y ≈ A sin ωt + B cos ωt + C on the settled part (gain √(A²+B²), phase atan2(B, A));
    its group delay is −dφ/dω by finite differences over ``freqs_hz`` (give a fine grid).
    """
    f = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
    if f.ndim != 1 or np.any(f <= 0) or np.any(f >= fs / 2):
        raise ValueError(f"freqs_hz must be in (0, fs/2 = {fs / 2}) Hz")
    if callable(system):
        gain = np.empty(f.size)
        phase = np.empty(f.size)
        for i, fi in enumerate(f):
            n_settle = int(math.ceil(settle_s * fs))
            n_meas = int(math.ceil(periods * fs / fi))
            tt = np.arange(n_settle + n_meas) / fs
            x = np.sin(2 * np.pi * fi * tt)
            y = np.asarray(system(x), dtype=float).reshape(-1)
            if y.shape != x.shape:
                raise ValueError(f"the filter function returned shape {y.shape} for an input of {x.shape}")
            ts, ys = tt[n_settle:], y[n_settle:]
            basis = np.column_stack(
                [np.sin(2 * np.pi * fi * ts), np.cos(2 * np.pi * fi * ts), np.ones_like(ts)]
            )
            (A, B, _C), *_ = np.linalg.lstsq(basis, ys, rcond=None)
            gain[i] = math.hypot(A, B)
            phase[i] = math.atan2(B, A)
        phase = np.unwrap(phase)
        gd = -np.gradient(phase, 2 * np.pi * f) if f.size > 1 else np.full(1, np.nan)
        return FrequencyResponse(f, gain, phase, gd)
    b, a = system
    _w, h = sps.freqz(b, a, worN=f, fs=fs)
    _w, gd_samples = sps.group_delay((b, a), w=f, fs=fs)
    return FrequencyResponse(f, np.abs(h), np.unwrap(np.angle(h)), np.asarray(gd_samples) / fs)

