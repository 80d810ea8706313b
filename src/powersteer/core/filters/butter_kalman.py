"""The Butterworth low-pass followed by the force-only Kalman filter (``filter.kind = "butter_kalman"``).

The Kalman stage's measurement noise is the Butterworth's output noise for white sensor noise σ
(σ·√(Σh²), :func:`white_noise_gain`), so it mainly upsamples and predicts. It reads ``filter.butterworth``
and the channel's ``filter.<channel>`` noise; no section of its own.
"""

from __future__ import annotations

import math

import numpy as np

from powersteer.core.filters.butterworth import ButterworthFilter
from powersteer.core.filters.kalman import ForceKalman, channel_arrays
from powersteer.core.filters.simple import Series
from powersteer.core.registry import register
from powersteer.core.schema import Section

__all__ = ["white_noise_gain"]


def white_noise_gain(sos: np.ndarray) -> float:
    """Output variance / input variance of a stable SOS filter for white input (Σ h[n]², exactly).

    From the state-space form (A, B, C, D): var = C X Cᵀ + D², X = A X Aᵀ + B Bᵀ (discrete Lyapunov).
    """
    from scipy import linalg, signal  # here: importing scipy.signal takes seconds, and only a design needs it

    a, b, c, d = signal.tf2ss(*signal.sos2tf(sos))
    x = linalg.solve_discrete_lyapunov(a, b @ b.T)
    return float((c @ x @ c.T + d @ d.T)[0, 0])


def _build(cfg: Section, channel: str, rate_hz: float) -> Series:
    sigma, q = channel_arrays(cfg, channel)
    bw = ButterworthFilter(cfg.butterworth.order, cfg.butterworth.cutoff_hz, rate_hz)
    kf = ForceKalman(1.0 / rate_hz, sigma * math.sqrt(white_noise_gain(bw.sos)), q)
    return Series(bw, kf, kind="butter_kalman")


register("filter", "butter_kalman", None, _build, "SPEC §3.4: the seed's Butterworth, then a Kalman filter")
