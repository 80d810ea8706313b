"""Passivity: the apparent admittance, its first non-passive frequency, the port energy."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import signal as sps

from powersteer.analysis.metrics._signals import _regular, _signal, _time

__all__ = ["apparent_admittance", "first_nonpassive_frequency", "min_port_energy"]


def apparent_admittance(
    t: Any, f: Any, v: Any, segment_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Measured apparent admittance Y(jω) = V(jω)/F(jω) (lit. §3.5) by the H1 estimator
    Y = S_FV/S_FF (Welch cross/auto spectra, Hann segments of ``segment_s``), with the F–v coherence.
    ``f``, ``v``: 1-D signals along one axis (force in N, velocity in m/s). Returns (freqs Hz, Y, γ²)."""
    t = _time(t)
    f = _signal(f, t.size, "f")
    v = _signal(v, t.size, "v")
    if f.ndim != 1 or v.ndim != 1:
        raise ValueError("apparent_admittance works on one axis: pass 1-D force and velocity")
    _grid, fs, (f, v) = _regular(t, f, v)
    nper = min(int(round(segment_s * fs)), f.size)
    if nper < 8:
        raise ValueError(f"apparent_admittance: segment of {nper} samples is too short")
    freqs, s_fv = sps.csd(f, v, fs=fs, nperseg=nper)
    _, s_ff = sps.welch(f, fs=fs, nperseg=nper)
    _, coh = sps.coherence(f, v, fs=fs, nperseg=nper)
    with np.errstate(divide="ignore", invalid="ignore"):
        y = s_fv / s_ff
    return freqs, y, coh


def first_nonpassive_frequency(
    freqs: Any, Y: Any, coherence: Any = None, *, min_coherence: float = 0.0, f_max_hz: float | None = None
) -> float | None:
    """Lowest frequency at which Re Y(jω) < 0, i.e. the device is not passive there (lit. §3.5: passive
    iff Re Y ≥ 0 for all ω); None if Re Y ≥ 0 everywhere checked. Only bins with f > 0, coherence ≥
    ``min_coherence`` and f ≤ ``f_max_hz`` count; the crossing is interpolated linearly between the last
    bin with Re Y ≥ 0 and the first with Re Y < 0. A pure delay d gives Re Y ∝ cos(ωd): 1/(4d) Hz."""
    freqs = np.asarray(freqs, dtype=float)
    re = np.real(np.asarray(Y))
    ok = (freqs > 0) & np.isfinite(re)
    if coherence is not None:
        ok &= np.asarray(coherence, dtype=float) >= min_coherence
    if f_max_hz is not None:
        ok &= freqs <= f_max_hz
    fr, rr = freqs[ok], re[ok]
    neg = np.flatnonzero(rr < 0)
    if neg.size == 0:
        return None
    i = int(neg[0])
    if i == 0:
        return float(fr[0])
    w = rr[i - 1] / (rr[i - 1] - rr[i])
    return float(fr[i - 1] + w * (fr[i] - fr[i - 1]))


def min_port_energy(t: Any, f: Any, v: Any) -> float:
    """Time-domain passivity (Weir & Colgate; lit. §3.5): min over t of E(t) = ∫₀ᵗ F·v dτ (J). A passive
    one-port keeps E(t) ≥ 0 for all t (starting at rest); a negative value is energy it gave back."""
    t = _time(t)
    f = _signal(f, t.size, "f")
    v = _signal(v, t.size, "v")
    p = f * v if f.ndim == 1 else np.sum(f * v, axis=1)
    e = np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t))])
    return float(e.min())

