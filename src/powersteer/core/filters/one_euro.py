"""The 1€ filter (Casiez, Roussel, Vogel, CHI 2012), per axis, on a 3-vector (literature.md §2).

Per axis, with ``freq = 1/T`` from the real interval T since the previous update (the sum of the
predicted ``dt``; the nominal sensor period if nothing was predicted) and
``alpha(fc) = 1 / (1 + tau/Te)``, ``tau = 1/(2π fc)``, ``Te = 1/freq``:

    dx      = (x_k − x̂_{k−1}) · freq          (against the previous *filtered* value, as the reference does)
    dx̂_k    = alpha(d_cutoff) dx + (1 − alpha(d_cutoff)) dx̂_{k−1}
    fc_k    = min_cutoff + beta |dx̂_k|
    x̂_k     = alpha(fc_k) x_k + (1 − alpha(fc_k)) x̂_{k−1}

The first measurement sets x̂ = x and dx̂ = 0 (the reference's first call). ``predict`` holds x̂.
``beta`` is in Hz per (signal unit / s).
"""

from __future__ import annotations

import math

import numpy as np

from powersteer.core.filters.base import StreamFilter, check_measurement, smoothing_factor
from powersteer.core.registry import register
from powersteer.core.schema import F, Section

__all__ = ["OneEuro", "OneEuroParams"]


class OneEuroParams(Section):
    min_cutoff_hz: float = F(1.0, "literature.md §2: authors' starting point fc_min = 1 Hz", gt=0.0)
    beta: float = F(0.0, "literature.md §2: authors' starting point beta = 0 (Hz per N/s)", ge=0.0)
    d_cutoff_hz: float = F(1.0, "literature.md §2: reference default dcutoff = 1 Hz", gt=0.0)


_INF = math.inf


class OneEuro(StreamFilter):
    """Streaming 1€ filter on a 3-vector (independent per axis)."""

    __slots__ = ("min_cutoff_hz", "beta", "d_cutoff_hz", "_xh", "_dxh", "_tau", "_init")
    kind = "one_euro"

    def __init__(
        self, nominal_period_s: float, min_cutoff_hz: float = 1.0, beta: float = 0.0, d_cutoff_hz: float = 1.0
    ) -> None:
        super().__init__(nominal_period_s)
        if not 0.0 < min_cutoff_hz < _INF:
            raise ValueError(f"one_euro min_cutoff_hz must be > 0, got {min_cutoff_hz!r}")
        if not 0.0 < d_cutoff_hz < _INF:
            raise ValueError(f"one_euro d_cutoff_hz must be > 0, got {d_cutoff_hz!r}")
        if not 0.0 <= beta < _INF:
            raise ValueError(f"one_euro beta must be >= 0, got {beta!r}")
        self.min_cutoff_hz = float(min_cutoff_hz)
        self.beta = float(beta)
        self.d_cutoff_hz = float(d_cutoff_hz)
        self.reset()

    def reset(self, z0: np.ndarray | None = None) -> None:
        """Uninitialised (z0 None), or as if z0 had been the first measurement."""
        self._tau = 0.0
        self._dxh = [0.0, 0.0, 0.0]
        if z0 is None:
            self._xh = [0.0, 0.0, 0.0]
            self._init = False
        else:
            self._xh = list(check_measurement(z0)[1])
            self._init = True

    def predict(self, dt: float) -> None:
        if not 0.0 < dt < _INF:
            raise self._bad_dt(dt)
        self._tau += dt

    def update(self, z: np.ndarray) -> None:
        _, zl = check_measurement(z)
        T = self._tau if self._tau > 0.0 else self.nominal_period_s
        self._tau = 0.0
        if not self._init:
            self._xh = zl
            self._dxh = [0.0, 0.0, 0.0]
            self._init = True
            return
        freq = 1.0 / T
        te = 1.0 / freq
        a_d = smoothing_factor(self.d_cutoff_hz, te)
        xh, dxh = self._xh, self._dxh
        fmin, beta = self.min_cutoff_hz, self.beta
        for a in range(3):
            x = zl[a]
            prev = xh[a]
            e = a_d * ((x - prev) * freq) + (1.0 - a_d) * dxh[a]
            dxh[a] = e
            fc = fmin + beta * math.fabs(e)
            al = smoothing_factor(fc, te)
            xh[a] = al * x + (1.0 - al) * prev

    @property
    def value(self) -> np.ndarray:
        return np.array(self._xh)


def _build(cfg: Section, channel: str, rate_hz: float) -> OneEuro:
    oe = cfg.one_euro
    return OneEuro(1.0 / rate_hz, oe.min_cutoff_hz, oe.beta, oe.d_cutoff_hz)


register("filter", "one_euro", OneEuroParams, _build, "literature.md §2")
