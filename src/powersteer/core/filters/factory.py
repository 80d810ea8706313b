"""Build a channel's filter from the configuration (``FilterParams.kind``)."""

from __future__ import annotations

import math

import numpy as np
from scipy import linalg, signal

from powersteer.core.filters.base import StreamFilter
from powersteer.core.filters.butterworth import ButterworthFilter
from powersteer.core.filters.kalman import ForceKalman, SeedKalman, SteadyKalman
from powersteer.core.filters.one_euro import OneEuro
from powersteer.core.filters.scheduled import ScheduledLead
from powersteer.core.filters.simple import PassThrough, Series
from powersteer.core.params import FilterParams

__all__ = ["make_filter", "CHANNELS", "KINDS", "white_noise_gain"]

#: the three filtered channels and their config attribute
CHANNELS = ("wrist_force", "wrist_torque", "probe_force")
KINDS = ("seed_kalman", "kalman", "kalman_steady", "butterworth", "one_euro", "butter_kalman", "scheduled", "none")


def white_noise_gain(sos: np.ndarray) -> float:
    """Output variance / input variance of a stable SOS filter for white input (Σ h[n]², exactly).

    From the state-space form (A, B, C, D): var = C X Cᵀ + D², X = A X Aᵀ + B Bᵀ (discrete Lyapunov).
    """
    a, b, c, d = signal.tf2ss(*signal.sos2tf(sos))
    x = linalg.solve_discrete_lyapunov(a, b @ b.T)
    return float((c @ x @ c.T + d @ d.T)[0, 0])


def make_filter(cfg: FilterParams, channel: str, sensor_rate_hz: float) -> StreamFilter:
    """The filter ``cfg.kind`` for one channel ("wrist_force", "wrist_torque" or "probe_force").

    ``sensor_rate_hz`` is the channel's nominal sensor rate: it sets the nominal period (used when
    an update follows no prediction, and for the steady-state gain) and the Butterworth design rate.
    "butter_kalman" is the Butterworth followed by the force-only Kalman filter; the Kalman stage's
    measurement noise is the Butterworth's output noise for white sensor noise σ
    (σ·√(Σh²), :func:`white_noise_gain`), so it mainly upsamples and predicts.
    """
    if channel not in CHANNELS:
        raise ValueError(f"unknown filter channel {channel!r}; use one of {', '.join(CHANNELS)}")
    try:
        rate = float(sensor_rate_hz)
    except (TypeError, ValueError):
        rate = math.nan
    if not 0.0 < rate < math.inf:
        raise ValueError(f"sensor_rate_hz must be a positive finite number, got {sensor_rate_hz!r}")
    period = 1.0 / rate
    ch = getattr(cfg, channel)
    sigma = np.array(ch.measurement_std, dtype=np.float64)
    q = np.array(ch.jerk_psd, dtype=np.float64)
    kind = cfg.kind
    if kind == "seed_kalman":
        return SeedKalman(period, sigma, q, ch.derivative_r_scale)
    if kind == "kalman":
        return ForceKalman(period, sigma, q)
    if kind == "kalman_steady":
        return SteadyKalman(period, sigma, q)
    if kind == "butterworth":
        return ButterworthFilter(cfg.butterworth.order, cfg.butterworth.cutoff_hz, rate)
    if kind == "one_euro":
        oe = cfg.one_euro
        return OneEuro(period, oe.min_cutoff_hz, oe.beta, oe.d_cutoff_hz)
    if kind == "scheduled":
        sc = cfg.scheduled
        sch = getattr(sc, channel)
        return ScheduledLead(period, min_cutoff_hz=sc.min_cutoff_hz, max_cutoff_hz=sc.max_cutoff_hz,
                             rate_cutoff_hz=sc.rate_cutoff_hz, schedule_cutoff_hz=sc.schedule_cutoff_hz,
                             threshold=sch.threshold, span=sch.span,
                             lead_s=sch.lead_s, interpolate=sch.interpolate)
    if kind == "butter_kalman":
        bw = ButterworthFilter(cfg.butterworth.order, cfg.butterworth.cutoff_hz, rate)
        kf = ForceKalman(period, sigma * math.sqrt(white_noise_gain(bw.sos)), q)
        return Series(bw, kf, kind="butter_kalman")
    if kind == "none":
        return PassThrough(period)
    raise ValueError(f"unknown filter kind {kind!r}; use one of {', '.join(KINDS)}")
