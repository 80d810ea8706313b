"""Transparency metrics for hand-guided admittance control, as pure functions of numpy arrays.

Every function takes a time vector ``t`` (s, strictly increasing) and signals sampled on it
(1-D, or 2-D with one row per sample), and returns numbers in SI units unless its name says
otherwise (``_mm``, ``_ms``, ``_um``, ``_mrad``). Formulas and sources are in each docstring;
"lit. §x" refers to the project's literature notes (reference/literature.md §3).

:func:`summarize` turns a recorded run (:func:`powersteer.record.read_log`) into the one
dictionary of headline numbers that ``powersteer sim`` prints.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal as sps
from scipy.spatial.transform import Rotation

from powersteer.config import AnalysisConfig, Config
from powersteer.record import TOPIC_COMMAND, TOPIC_ROBOT_STATE, TOPIC_TRUTH, TOPIC_WRIST_RAW

__all__ = [
    "NoiseStats",
    "FrequencyResponse",
    "CoastResult",
    "ForceStats",
    "static_noise",
    "noise_reduction",
    "segment_summary",
    "resample",
    "xcorr_lag",
    "frequency_response",
    "force_required_for_speed",
    "apparent_damping",
    "hand_force_stats",
    "hand_work",
    "hysteresis_state",
    "release_times",
    "coasting",
    "speed_of",
    "sparc",
    "ldlj",
    "tracking_error",
    "contact_force_stats",
    "pose_jitter",
    "lift_off_events",
    "hands_off_drift",
    "apparent_admittance",
    "first_nonpassive_frequency",
    "min_port_energy",
    "summarize",
]


# ------------------------------------------------------------------------------------------------
# Input checks and grids
# ------------------------------------------------------------------------------------------------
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


# ------------------------------------------------------------------------------------------------
# Static noise
# ------------------------------------------------------------------------------------------------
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


# ------------------------------------------------------------------------------------------------
# Lag
# ------------------------------------------------------------------------------------------------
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


# ------------------------------------------------------------------------------------------------
# Filter frequency response
# ------------------------------------------------------------------------------------------------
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


# ------------------------------------------------------------------------------------------------
# Effort
# ------------------------------------------------------------------------------------------------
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


# ------------------------------------------------------------------------------------------------
# Release: coasting and stop time
# ------------------------------------------------------------------------------------------------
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


# ------------------------------------------------------------------------------------------------
# Smoothness
# ------------------------------------------------------------------------------------------------
def speed_of(v: Any) -> np.ndarray:
    """Speed profile s = |v|: 1-D input is taken as a speed (abs); rows use the norm of columns 0..2."""
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:
        return np.abs(v)
    return np.sqrt(np.sum(v[:, :3] ** 2, axis=1))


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


# ------------------------------------------------------------------------------------------------
# Tracking
# ------------------------------------------------------------------------------------------------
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


# ------------------------------------------------------------------------------------------------
# Contact and holds
# ------------------------------------------------------------------------------------------------
def contact_force_stats(
    t: Any, f: Any, window: tuple[float, float] | None = None
) -> tuple[float, float, float]:
    """Contact-force stability during a hold (lit. §3.6): (mean, σ, peak-to-peak) of |F_contact| in
    ``window`` (the whole signal if None). ``f``: (N,) contact force or (N, 3) vectors (norm)."""
    t = _time(t)
    fm = _norm_rows(_signal(f, t.size, "f"))[_mask_window(t, window)]
    if fm.size < 2:
        raise ValueError("contact_force_stats: fewer than 2 samples in the window")
    return float(fm.mean()), float(fm.std(ddof=1)), float(np.ptp(fm))


def pose_jitter(t: Any, pose: Any, window: tuple[float, float] | None = None) -> dict[str, float]:
    """Probe pose jitter during a hold (lit. §3.6, image stability proxy): RMS and max distance of the
    position from its mean (µm) and RMS and max angle of the orientation from its mean (mrad).
    ``pose``: (N, 6) UR poses (x, y, z, rotation vector)."""
    t = _time(t)
    p = _signal(pose, t.size, "pose")
    if p.ndim != 2 or p.shape[1] != 6:
        raise ValueError(f"pose must be (N, 6) x, y, z, rx, ry, rz (got {p.shape})")
    p = p[_mask_window(t, window)]
    if p.shape[0] < 2:
        raise ValueError("pose_jitter: fewer than 2 samples in the window")
    d = np.linalg.norm(p[:, :3] - p[:, :3].mean(axis=0), axis=1)
    rot = Rotation.from_rotvec(p[:, 3:])
    ang = (rot.mean().inv() * rot).magnitude()
    return {
        "position_rms_um": float(np.sqrt(np.mean(d * d)) * 1e6),
        "position_max_um": float(d.max() * 1e6),
        "angle_rms_mrad": float(np.sqrt(np.mean(ang * ang)) * 1e3),
        "angle_max_mrad": float(ang.max() * 1e3),
    }


def lift_off_events(
    t: Any, f: Any, contact_n: float, lift_off_n: float, window: tuple[float, float] | None = None
) -> np.ndarray:
    """Times of lift-offs ("bounces", SPEC §1/§3.5): the contact force falls from ≥ ``contact_n`` to below
    ``lift_off_n`` (< contact_n: hysteresis, so chatter around one threshold counts once). Only
    transitions inside ``window`` count. ``f``: (N,) contact force or (N, 3) vectors (norm)."""
    t = _time(t)
    fm = _norm_rows(_signal(f, t.size, "f"))
    state = hysteresis_state(fm, contact_n, lift_off_n, initial=False)
    times = _falling_times(t, fm, state, lift_off_n)
    if window is not None:
        times = times[(times >= window[0]) & (times <= window[1])]
    return times


def hands_off_drift(t: Any, position: Any, window: tuple[float, float] | None = None) -> float:
    """Hands-off drift (m): max_t |p(t) − p(t0)| of the TCP position over a window in which nobody
    touches the tool (a perfect holder stays put). ``position``: (N, 3) or (N, 6) poses."""
    t = _time(t)
    p = _signal(position, t.size, "position")
    if p.ndim != 2 or p.shape[1] < 3:
        raise ValueError(f"position must be (N, 3) or (N, 6) (got {p.shape})")
    p = p[_mask_window(t, window), :3]
    if p.shape[0] < 1:
        raise ValueError("hands_off_drift: no samples in the window")
    return float(np.max(np.linalg.norm(p - p[0], axis=1)))


# ------------------------------------------------------------------------------------------------
# Passivity
# ------------------------------------------------------------------------------------------------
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


# ------------------------------------------------------------------------------------------------
# Summary of a recorded run
# ------------------------------------------------------------------------------------------------
def _get(scenario: Any, key: str) -> Any:
    if scenario is None or isinstance(scenario, str):
        return None
    if isinstance(scenario, Mapping):
        return scenario.get(key)
    return getattr(scenario, key, None)


def _windows(value: Any) -> list[tuple[float, float]] | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.shape == (2,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2 or np.any(arr[:, 1] <= arr[:, 0]):
        raise ValueError(f"scenario windows must be (t0, t1) pairs with t1 > t0 (got {value!r})")
    return [(float(a), float(b)) for a, b in arr]


def _runs(t: np.ndarray, mask: np.ndarray, min_s: float, settle_s: float) -> list[tuple[float, float]]:
    """Contiguous True runs of ``mask`` as (t0 + settle, t1), keeping those at least ``min_s`` long."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    out = []
    for s, e in zip(starts, ends, strict=True):
        t0, t1 = t[s] + settle_s, t[e]
        if t1 - t0 >= min_s:
            out.append((float(t0), float(t1)))
    return out


def _clean(t: np.ndarray, *xs: np.ndarray) -> tuple[np.ndarray, ...]:
    """Drop samples whose time does not increase (duplicates from a stalled source)."""
    keep = np.concatenate([[True], np.diff(t) > 0]) & np.isfinite(t)
    while np.any(np.diff(t[keep]) <= 0):  # out-of-order stragglers
        tk = t[keep]
        bad = np.flatnonzero(np.diff(tk) <= 0) + 1
        keep[np.flatnonzero(keep)[bad]] = False
    return (t[keep],) + tuple(x[keep] for x in xs)


def _fnone(x: float | None, scale: float = 1.0) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(x) * scale


#: command reasons that shape a healthy command (caps and slew limit), as opposed to faults and fixtures
LIMITER_REASONS = frozenset({"speed_cap", "angular_speed_cap", "accel_cap"})


def summarize(
    log_tables: Mapping[str, Any], scenario: Any = None, *, config: Config | AnalysisConfig | None = None
) -> dict[str, Any]:
    """Headline metrics of one recorded run (``read_log`` output), for ``powersteer sim``.

    Physical quantities come from ``/truth`` when present (the twin), else from the measurements
    (``/control/command`` filtered forces, ``/robot/state``). ``scenario`` may be a name (str) or a
    mapping/object with optional windows, each a (t0, t1) pair or a list of them (s, log time):
    ``static_s`` (nothing moves, nobody touches: static noise), ``holds_s`` (probe held on the
    patient, hands off: contact stability, lift-offs), ``hands_off_s`` (drift). Windows not given are
    found in the data with the thresholds of :class:`AnalysisConfig`: hands off = |F_hand| below
    ``release_force_n`` (back on above ``grasp_force_n``); in contact = |F_probe| ≥ ``contact_force_n``
    (off below ``lift_off_force_n``); still = |v| < ``stop_speed_mps``.

    Keys (None where a metric does not apply to the run):
    ``static_noise_raw_max_abs_n`` / ``static_noise_filtered_max_abs_n``: [x, y, z] max |F − mean| in
    the static window, raw wrist force rotated to the base frame with the home rotation
    (``frames.wrist_zyx_rad``) vs filtered hand force; ``hand_force_mean_n``, ``hand_force_rms_n``,
    ``hand_force_peak_n``, ``hand_force_p95_n``, ``hand_work_j``; ``max_speed_mps``;
    ``coast_distance_mm`` (∫|v|dt from the release — the twin's grip let go where ``/truth`` records it,
    else the hand force falling below ``release_force_n`` — until the robot stops: slow drift afterwards is
    ``hands_off_drift_mm``'s), ``release_speed_mps`` (the TCP speed at that release) and ``stop_time_ms``:
    the worst over all releases (stop time and distance
    run to the release window's end when the robot never dropped below the stop speed in it);
    ``contact_force_mean_n``, ``contact_force_std_n``, ``contact_force_ptp_n`` over the holds;
    ``lift_off_events``: count in the holds (over the whole run when there is contact but no hold);
    ``hands_off_drift_mm``: worst over hands-off windows (where ``/truth`` records the twin's ``grip``:
    the windows in which the hand does not hold the tool); ``phase_lag_ms``: filtered behind true hand
    force by cross-correlation (twin runs with motion only); ``velocity_tracking_rms_mps``,
    ``velocity_tracking_max_mps``; ``sparc`` and ``ldlj`` of the speed in the longest hands-on run;
    ``safety_events``: {reason: number of onsets} for every command reason except ``fixture``,
    ``not_armed`` and the shaping limits; ``limiter_cycles``: {reason: number of cycles} for those limits
    (``LIMITER_REASONS``: the speed caps and the acceleration cap, which shape a healthy command; their
    onsets alone would not tell a one-cycle clip from a held limit).
    """
    if isinstance(config, Config):
        acfg, wrist_zyx = config.analysis, config.frames.wrist_zyx_rad
    else:
        acfg = config if config is not None else AnalysisConfig()
        wrist_zyx = Config().frames.wrist_zyx_rad
    out: dict[str, Any] = dict.fromkeys(
        (
            "static_noise_raw_max_abs_n",
            "static_noise_filtered_max_abs_n",
            "hand_force_mean_n",
            "hand_force_rms_n",
            "hand_force_peak_n",
            "hand_force_p95_n",
            "hand_work_j",
            "max_speed_mps",
            "coast_distance_mm",
            "release_speed_mps",
            "stop_time_ms",
            "contact_force_mean_n",
            "contact_force_std_n",
            "contact_force_ptp_n",
            "lift_off_events",
            "hands_off_drift_mm",
            "phase_lag_ms",
            "velocity_tracking_rms_mps",
            "velocity_tracking_max_mps",
            "sparc",
            "ldlj",
            "safety_events",
            "limiter_cycles",
        )
    )
    out["scenario"] = scenario if isinstance(scenario, str) else _get(scenario, "name")

    def table(topic: str) -> Any:
        tb = log_tables.get(topic)
        return tb if tb is not None and len(tb) >= 2 else None

    cmd, state, truth, wrist = (
        table(TOPIC_COMMAND),
        table(TOPIC_ROBOT_STATE),
        table(TOPIC_TRUTH),
        table(TOPIC_WRIST_RAW),
    )

    # -- robot motion --------------------------------------------------------------------------
    t_s = pose = twist = None
    if state is not None:
        t_s, pose, twist = _clean(
            np.asarray(state.t, float),
            np.asarray(state["tcp_pose"], float),
            np.asarray(state["tcp_twist"], float),
        )
        out["max_speed_mps"] = float(speed_of(twist).max())

    # -- hand force: truth if present, else the filtered command input -------------------------
    t_h = f_h = None
    src = truth if truth is not None and "hand_wrench_base" in truth else cmd
    if src is not None and "hand_wrench_base" in src:
        t_h, f_h = _clean(np.asarray(src.t, float), np.asarray(src["hand_wrench_base"], float)[:, :3])
    # the twin records whether the hand holds the tool at all (a hand easing off below release_force_n at the
    # end of a slide still holds it and moves it): releases, grasps and hands-off drift follow it where it is
    t_g = grip = None
    if truth is not None and "grip" in truth:
        t_g, grip = _clean(np.asarray(truth.t, float), np.asarray(truth["grip"], bool))
    # -- contact force: truth if present, else filtered ---------------------------------------
    t_c = f_c = None
    src_c = truth if truth is not None and "probe_force_base" in truth else cmd
    if src_c is not None and "probe_force_base" in src_c:
        t_c, f_c = _clean(np.asarray(src_c.t, float), np.asarray(src_c["probe_force_base"], float))

    hands_on = None
    if t_h is not None and t_h.size >= 2:
        fs = hand_force_stats(t_h, f_h)
        out.update(
            hand_force_mean_n=fs.mean,
            hand_force_rms_n=fs.rms,
            hand_force_peak_n=fs.peak,
            hand_force_p95_n=fs.p95,
        )
        hands_on = hysteresis_state(_norm_rows(f_h), acfg.grasp_force_n, acfg.release_force_n, initial=False)
        if t_s is not None:
            out["hand_work_j"] = hand_work(t_h, f_h, resample(t_s, twist[:, :3], t_h))[0]

    in_contact = None
    if t_c is not None and t_h is not None:
        fcm = resample(t_c, _norm_rows(f_c), t_h)
        in_contact = hysteresis_state(fcm, acfg.contact_force_n, acfg.lift_off_force_n, initial=False)

    # -- windows -------------------------------------------------------------------------------
    static_w = _windows(_get(scenario, "static_s"))
    holds_w = _windows(_get(scenario, "holds_s"))
    off_w = _windows(_get(scenario, "hands_off_s"))
    if hands_on is not None:
        off_mask = ~hands_on
        if off_w is None:
            off_w = _runs(t_h, off_mask, acfg.min_window_s, acfg.window_settle_s)
        if static_w is None and t_s is not None:
            still = resample(t_s, speed_of(twist), t_h) < acfg.stop_speed_mps
            m = off_mask & still & (~in_contact if in_contact is not None else True)
            if truth is not None and "segment" in truth:
                # the twin labels its segments: where it has a "static" one (hands off from the start, as in
                # the tour), the noise is measured there, not after a release whose tool still rings
                tt = np.asarray(truth.t, float)
                lab = np.asarray(truth["segment"]) == "static"
                if lab.any():
                    m = m & lab[np.clip(np.searchsorted(tt, t_h, side="right") - 1, 0, tt.size - 1)]
            runs = _runs(t_h, m, acfg.min_window_s, acfg.window_settle_s)
            static_w = [max(runs, key=lambda w: w[1] - w[0])] if runs else None
        if holds_w is None and in_contact is not None:
            # a hold runs from the first contact in a hands-off window to the window's end, so the
            # lift-offs (bounces) inside it belong to it
            holds_w = []
            for w0, w1 in off_w:
                c = np.flatnonzero(in_contact & (t_h >= w0) & (t_h <= w1))
                if c.size and w1 - (t_h[c[0]] + acfg.window_settle_s) >= acfg.min_window_s:
                    holds_w.append((float(t_h[c[0]] + acfg.window_settle_s), w1))

    # -- static noise --------------------------------------------------------------------------
    if static_w:
        w0 = static_w[0]
        if wrist is not None:
            tw = np.asarray(wrist.t, float)
            m = _mask_window(tw, w0)
            if np.count_nonzero(m) >= 2:
                base_R_sensor = Rotation.from_euler("ZYX", wrist_zyx).as_matrix()
                f_base = np.asarray(wrist["wrench_sensor"], float)[m, :3] @ base_R_sensor.T
                out["static_noise_raw_max_abs_n"] = static_noise(f_base).max_abs.tolist()
        if cmd is not None:
            tc = np.asarray(cmd.t, float)
            m = _mask_window(tc, w0)
            if np.count_nonzero(m) >= 2:
                fcmd = np.asarray(cmd["hand_wrench_base"], float)[m, :3]
                out["static_noise_filtered_max_abs_n"] = static_noise(fcmd).max_abs.tolist()

    # -- releases: coasting and stop time ------------------------------------------------------
    if t_h is not None and t_s is not None:
        if grip is not None:
            rel = t_g[1:][~grip[1:] & grip[:-1]]
            grasps = t_g[1:][grip[1:] & ~grip[:-1]]
        else:
            rel = release_times(t_h, f_h, acfg.release_force_n, acfg.grasp_force_n)
            grasps = t_h[1:][hands_on[1:] & ~hands_on[:-1]]
        dists, stops, speeds = [], [], []
        for tr in rel:
            later = grasps[grasps > tr]
            t_end = float(later[0]) if later.size else float(t_s[-1])
            if not (t_s[0] <= tr < min(t_end, t_s[-1])):
                continue
            c = coasting(t_s, twist, float(tr), acfg.stop_speed_mps, t_end)
            dists.append(c.distance_to_stop_m)
            stops.append(c.stop_time_s if math.isfinite(c.stop_time_s) else t_end - tr)
            speeds.append(float(np.interp(tr, t_s, speed_of(twist))))
        if dists:
            worst = int(np.argmax(dists))
            out["coast_distance_mm"] = dists[worst] * 1e3
            out["release_speed_mps"] = speeds[worst]
            out["stop_time_ms"] = max(stops) * 1e3

    # -- contact during holds, lift-offs -------------------------------------------------------
    if t_c is not None:
        if holds_w:
            m = np.zeros(t_c.shape, dtype=bool)
            for w in holds_w:
                m |= _mask_window(t_c, w)
            if np.count_nonzero(m) >= 2:
                fm = _norm_rows(f_c)[m]
                out.update(
                    contact_force_mean_n=float(fm.mean()),
                    contact_force_std_n=float(fm.std(ddof=1)),
                    contact_force_ptp_n=float(np.ptp(fm)),
                )
            n = sum(
                lift_off_events(t_c, f_c, acfg.contact_force_n, acfg.lift_off_force_n, w).size
                for w in holds_w
            )
            out["lift_off_events"] = int(n)
        elif np.any(_norm_rows(f_c) >= acfg.contact_force_n):
            out["lift_off_events"] = int(
                lift_off_events(t_c, f_c, acfg.contact_force_n, acfg.lift_off_force_n).size
            )

    # -- drift ---------------------------------------------------------------------------------
    drift_w = off_w
    if _get(scenario, "hands_off_s") is None and grip is not None:
        drift_w = _runs(t_g, ~grip, acfg.min_window_s, acfg.window_settle_s)
    if drift_w and t_s is not None:
        drifts = [hands_off_drift(t_s, pose, w) for w in drift_w if np.count_nonzero(_mask_window(t_s, w))]
        if drifts:
            out["hands_off_drift_mm"] = max(drifts) * 1e3

    # -- lag of the filtered hand force behind the truth ---------------------------------------
    if (
        truth is not None
        and cmd is not None
        and t_h is not None
        and np.max(np.std(f_h, axis=0)) >= acfg.lag_min_force_std_n
    ):
        tc, fcmd = _clean(np.asarray(cmd.t, float), np.asarray(cmd["hand_wrench_base"], float)[:, :3])
        try:
            out["phase_lag_ms"] = _fnone(xcorr_lag(t_h, f_h, tc, fcmd, acfg.max_lag_s), 1e3)
        except ValueError:
            pass

    # -- velocity tracking ---------------------------------------------------------------------
    if cmd is not None and t_s is not None:
        tc, vc = _clean(np.asarray(cmd.t, float), np.asarray(cmd["twist"], float)[:, :3])
        if tc.size >= 2:
            rms, mx = tracking_error(tc, vc, resample(t_s, twist[:, :3], tc))
            out.update(velocity_tracking_rms_mps=rms, velocity_tracking_max_mps=mx)

    # -- smoothness over the longest hands-on movement -----------------------------------------
    if hands_on is not None and t_s is not None:
        runs = _runs(t_h, hands_on, acfg.min_window_s, 0.0)
        if runs:
            w = max(runs, key=lambda r: r[1] - r[0])
            m = _mask_window(t_s, w)
            if np.count_nonzero(m) >= 5 and speed_of(twist[m]).max() > acfg.stop_speed_mps:
                s = speed_of(twist[m])
                out["sparc"] = sparc(
                    t_s[m],
                    s,
                    fc_hz=acfg.sparc_cutoff_hz,
                    amp_threshold=acfg.sparc_amp_threshold,
                    pad_level=acfg.sparc_pad_level,
                )
                out["ldlj"] = ldlj(t_s[m], s)

    # -- safety interventions ------------------------------------------------------------------
    if cmd is not None and "reasons" in cmd:
        counts: dict[str, int] = {}
        cycles: dict[str, int] = {}
        prev: set[str] = set()
        for rs in cmd["reasons"]:
            cur = set(rs) if isinstance(rs, list | tuple | np.ndarray) else set()
            for r in cur - prev:
                if r not in ("fixture", "not_armed") and r not in LIMITER_REASONS:
                    counts[r] = counts.get(r, 0) + 1
            for r in cur & LIMITER_REASONS:
                cycles[r] = cycles.get(r, 0) + 1
            prev = cur
        out["safety_events"] = counts
        out["limiter_cycles"] = cycles

    for k, v in out.items():
        if isinstance(v, float) and not math.isfinite(v):
            out[k] = None
    return out


def noise_reduction(raw_max_abs: Any, filtered_max_abs: Any) -> float | None:
    """The smallest over the axes of raw / filtered static max |noise| (the bench's target number, issue 6);
    axes whose filtered noise is exactly zero are skipped; None without the numbers."""
    if not raw_max_abs or not filtered_max_abs:
        return None
    ratios = [float(r) / float(f) for r, f in zip(raw_max_abs, filtered_max_abs, strict=True) if f > 0]
    return min(ratios) if ratios else None


#: the figures :func:`segment_summary` keeps for a segment, by its name (others: ``DEFAULT_SEGMENT_KEYS``)
SEGMENT_KEYS: dict[str, tuple[str, ...]] = {
    "static": ("noise_reduction", "static_noise_raw_max_abs_n", "static_noise_filtered_max_abs_n",
               "hands_off_drift_mm"),
    "circles": ("phase_lag_ms", "hand_force_rms_n", "max_speed_mps", "sparc"),
    "stroke": ("phase_lag_ms", "hand_force_peak_n", "max_speed_mps", "sparc"),
    "release": ("coast_distance_mm", "release_speed_mps", "stop_time_ms", "hands_off_drift_mm"),
    "scan": ("contact_force_mean_n", "contact_force_std_n", "lift_off_events", "max_speed_mps",
             "hands_off_drift_mm"),
    "palpation": ("contact_force_mean_n", "contact_force_std_n", "lift_off_events", "max_speed_mps",
                  "hands_off_drift_mm"),
}
DEFAULT_SEGMENT_KEYS = ("hand_force_rms_n", "max_speed_mps")


def segment_summary(log_tables: Mapping[str, Any], *, config: Config | AnalysisConfig | None = None
                    ) -> list[dict[str, Any]]:
    """Per-segment figures of a run whose ``/truth`` labels its scenario segments (the twin's tour): each
    segment's window of every table through :func:`summarize`, keeping the figures that segment exists to
    show (``SEGMENT_KEYS``) and its limiter cycles. ``noise_reduction`` is min over x, y, z of raw / filtered
    static max |noise|. The ``held`` label (before the scenario starts) is skipped; [] without labels.

    With a full :class:`Config`, a segment that one of the bench's targets (``evaluation.target_*``, issue 6)
    is about carries ``targets``: {figure: {"target": text, "met": bool}} — static noise reduction, circles
    lag, lift-offs in a scan or palpation. (The coast target is for a 5 N release; the tour's release is
    faster, so its coast is shown with its release speed, not judged.)"""
    truth = log_tables.get(TOPIC_TRUTH)
    if truth is None or len(truth) < 2 or "segment" not in truth:
        return []
    t = np.asarray(truth.t, float)
    lab = np.asarray(truth["segment"])
    change = np.flatnonzero(lab[1:] != lab[:-1]) + 1
    starts, ends = np.concatenate([[0], change]), np.concatenate([change, [lab.size]])
    out: list[dict[str, Any]] = []
    for i0, i1 in zip(starts, ends, strict=True):
        name = str(lab[i0])
        if name == "held" or i1 - i0 < 2:
            continue
        t0, t1 = float(t[i0]), float(t[i1 - 1])
        windowed = {k: tab.window(t0, t1) for k, tab in log_tables.items()}
        m = summarize(windowed, name, config=config)
        m["noise_reduction"] = noise_reduction(m.get("static_noise_raw_max_abs_n"),
                                               m.get("static_noise_filtered_max_abs_n"))
        row: dict[str, Any] = {"segment": name, "t0_s": t0, "t1_s": t1}
        row.update({k: m.get(k) for k in SEGMENT_KEYS.get(name, DEFAULT_SEGMENT_KEYS)})
        row["limiter_cycles"] = m.get("limiter_cycles") or {}
        if isinstance(config, Config):
            targets = _segment_targets(name, row, config.evaluation)
            if targets:
                row["targets"] = targets
        out.append(row)
    return out


def _segment_targets(name: str, row: Mapping[str, Any], ev: Any) -> dict[str, dict[str, Any]]:
    def check(key: str, text: str, ok: Callable[[Any], bool]) -> dict[str, dict[str, Any]]:
        v = row.get(key)
        return {key: {"target": text, "met": v is not None and bool(ok(v))}}

    if name == "static":
        return check("noise_reduction", f">= {ev.target_noise_reduction:g}x",
                     lambda v: v >= ev.target_noise_reduction)
    if name == "circles":
        return check("phase_lag_ms", f"|lag| <= {ev.target_phase_lag_ms:g} ms",
                     lambda v: abs(v) <= ev.target_phase_lag_ms)
    if name in ("scan", "palpation"):
        return check("lift_off_events", f"<= {ev.target_lift_offs}", lambda v: v <= ev.target_lift_offs)
    return {}
