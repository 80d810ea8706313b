"""Release and coast: grasp/release hysteresis, release instants, the coast distance and stop time."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from powersteer.analysis.metrics._signals import _norm_rows, _signal, _time, speed_of

__all__ = ["CoastResult", "coasting", "hysteresis_state", "release_times"]


def hysteresis_state(x: Any, high: float, low: float, initial: bool | None = None) -> np.ndarray:
    """Boolean state per sample: turns on when ``x >= high``, off when ``x < low`` (low < high), holds
    in between. The state before the first decisive sample is ``initial`` (default: ``x[0] >= high``)."""
    x = np.asarray(x, dtype=float)
    if not low < high:
        raise ValueError(f"hysteresis needs low < high (got low={low}, high={high})")
    code = np.where(x >= high, 1.0, np.where(x < low, 0.0, np.nan))
    idx = np.where(np.isnan(code), 0, np.arange(code.size))
    np.maximum.accumulate(idx, out=idx)
    filled = code[idx]
    start = bool(x[0] >= high) if initial is None else bool(initial)
    if np.isnan(code[0]):
        first = np.flatnonzero(~np.isnan(code))
        stop = first[0] if first.size else code.size
        filled[:stop] = 1.0 if start else 0.0
    return filled == 1.0


def _falling_times(t: np.ndarray, x: np.ndarray, state: np.ndarray, level: float) -> np.ndarray:
    """Times at which ``state`` goes True -> False, interpolated to where ``x`` crosses ``level``."""
    idx = np.flatnonzero(state[:-1] & ~state[1:]) + 1
    out = np.empty(idx.size)
    for j, i in enumerate(idx):
        x0, x1 = x[i - 1], x[i]
        w = (x0 - level) / (x0 - x1) if x0 != x1 else 1.0
        out[j] = t[i - 1] + min(max(w, 0.0), 1.0) * (t[i] - t[i - 1])
    return out


def release_times(t: Any, f: Any, release_n: float, grasp_n: float) -> np.ndarray:
    """Release instants (lit. §3.4): |F_h| drops below ``release_n`` after having been at least
    ``grasp_n`` (hysteresis), interpolated to the crossing of ``release_n``."""
    t = _time(t)
    fm = _norm_rows(_signal(f, t.size, "f"))
    on = hysteresis_state(fm, grasp_n, release_n, initial=False)
    return _falling_times(t, fm, on, release_n)


@dataclass(frozen=True)
class CoastResult:
    distance_m: float  # ∫_{t_rel}^{t_end} |v| dt (all motion after the release, drift included)
    stop_time_s: float  # from t_rel until |v| stays below the stop speed; NaN if it never does
    distance_to_stop_m: float  # ∫_{t_rel}^{t_rel + t_stop} |v| dt (to t_end if it never stops)


def coasting(
    t: Any, v: Any, t_release: float, stop_speed_mps: float, t_end: float | None = None
) -> CoastResult:
    """Coasting after a release (lit. §3.4): d_c = ∫_{t_rel}^{t_end} |v| dt (t_end = next grasp or end of
    data, standing in for ∞) and t_stop = time from t_rel until |v| < ``stop_speed_mps`` for good.

    A first-order decay v = v0·e^{−t/τ} gives d_c = v0·τ and t_stop = τ·ln(v0/v_stop); the deadband law
    behind a first-order filter after a step release from F0 gives d_c = α·τ·[(F0 − η) − η·ln(F0/η)].
    ``v``: (N,) speeds or (N, k) velocity rows (the norm of the first 3 columns is used).
    """
    t = _time(t)
    s = speed_of(_signal(v, t.size, "v"))
    end = t[-1] if t_end is None else min(float(t_end), t[-1])
    if not (t[0] <= t_release < end):
        raise ValueError(f"t_release {t_release} must lie inside the data ({t[0]}, {end})")
    inner = (t > t_release) & (t < end)
    tt = np.concatenate([[t_release], t[inner], [end]])
    ss = np.concatenate([[np.interp(t_release, t, s)], s[inner], [np.interp(end, t, s)]])
    dist = float(np.trapezoid(ss, tt))
    above = np.flatnonzero(ss >= stop_speed_mps)
    if above.size == 0:
        stop, to_stop = 0.0, 0.0
    elif above[-1] == ss.size - 1:
        stop, to_stop = float("nan"), dist
    else:
        i = above[-1]
        w = (ss[i] - stop_speed_mps) / (ss[i] - ss[i + 1])
        t_stop = tt[i] + w * (tt[i + 1] - tt[i])
        stop = float(t_stop - t_release)
        to_stop = float(np.trapezoid(np.append(ss[: i + 1], stop_speed_mps), np.append(tt[: i + 1], t_stop)))
    return CoastResult(distance_m=dist, stop_time_s=stop, distance_to_stop_m=to_stop)

