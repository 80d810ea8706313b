"""Causal Butterworth low-pass, streamed sample by sample (SPEC §3.4: the seed's 5th-order 5 Hz comparison).

Designed with ``scipy.signal.butter(order, cutoff, output="sos", fs=sensor_rate)``. Each second-order
section runs in direct form II transposed with its own two-element state per axis, the same
recursion as ``scipy.signal.sosfilt``:

    y = b0 x + s1;   s1 = b1 x − a1 y + s2;   s2 = b2 x − a2 y

The filter assumes uniform sampling at the design rate: ``update`` ignores the real interval, and
``predict`` holds the last output.
"""

from __future__ import annotations

import math

import numpy as np

from powersteer.core.filters.base import StreamFilter, check_measurement
from powersteer.core.registry import register
from powersteer.core.schema import F, Section

__all__ = ["ButterworthFilter", "butterworth_sos", "ButterworthParams"]


class ButterworthParams(Section):
    order: int = F(5, "SPEC §3.4: the seed compared a 5th-order Butterworth", ge=1, le=10)
    cutoff_hz: float = F(5.0, "SPEC §3.4: 5 Hz cutoff", gt=0.0)


_INF = math.inf


def butterworth_sos(order: int, cutoff_hz: float, sample_rate_hz: float) -> np.ndarray:
    """Second-order sections of a digital Butterworth low-pass (ValueError unless cutoff < Nyquist)."""
    if not (isinstance(order, int | np.integer) and order >= 1):
        raise ValueError(f"butterworth order must be an integer >= 1, got {order!r}")
    nyq = 0.5 * sample_rate_hz
    if not 0.0 < cutoff_hz < nyq:
        raise ValueError(
            f"butterworth cutoff_hz = {cutoff_hz} must be in (0, {nyq}) Hz, below half the sensor rate "
            f"({sample_rate_hz} Hz); lower filter.butterworth.cutoff_hz"
        )
    from scipy import signal  # here: importing scipy.signal takes seconds, and only a design needs it

    return signal.butter(int(order), cutoff_hz, btype="low", output="sos", fs=sample_rate_hz)


class ButterworthFilter(StreamFilter):
    """Streaming SOS Butterworth low-pass on a 3-vector; ``sos`` is public (n_sections × 6)."""

    __slots__ = ("sos", "order", "cutoff_hz", "_coef", "_state", "_zi_unit", "_y")
    kind = "butterworth"

    def __init__(self, order: int, cutoff_hz: float, sample_rate_hz: float) -> None:
        if not 0.0 < sample_rate_hz < _INF:
            raise ValueError(f"sample_rate_hz must be a positive finite number, got {sample_rate_hz!r}")
        super().__init__(1.0 / sample_rate_hz)
        self.order = int(order)
        self.cutoff_hz = float(cutoff_hz)
        self.sos = butterworth_sos(order, cutoff_hz, sample_rate_hz)
        if np.any(self.sos[:, 3] != 1.0):  # scipy normalises a0 = 1; the recursion relies on it
            self.sos = self.sos / self.sos[:, 3:4]
        # per section: (b0, b1, b2, a1, a2)
        self._coef = [tuple(float(c) for c in row[[0, 1, 2, 4, 5]]) for row in self.sos]
        from scipy import signal

        self._zi_unit = signal.sosfilt_zi(self.sos)  # steady state for a unit constant input
        self.reset()

    def reset(self, z0: np.ndarray | None = None) -> None:
        """Zero state (z0 None), or the steady state of a constant input z0 (output = z0 at once)."""
        n = len(self._coef)
        if z0 is None:
            self._state = [[0.0] * (2 * n) for _ in range(3)]
            self._y = [0.0, 0.0, 0.0]
        else:
            _, zl = check_measurement(z0)
            self._state = [(self._zi_unit * v).ravel().tolist() for v in zl]
            self._y = list(zl)

    def predict(self, dt: float) -> None:
        if not 0.0 < dt < _INF:
            raise self._bad_dt(dt)

    def update(self, z: np.ndarray) -> None:
        _, zl = check_measurement(z)
        coef = self._coef
        y = self._y
        for a in range(3):
            st = self._state[a]
            v = zl[a]
            i = 0
            for b0, b1, b2, a1, a2 in coef:
                out = b0 * v + st[i]
                st[i] = b1 * v - a1 * out + st[i + 1]
                st[i + 1] = b2 * v - a2 * out
                v = out
                i += 2
            y[a] = v

    @property
    def value(self) -> np.ndarray:
        return np.array(self._y)


def _build(cfg: Section, channel: str, rate_hz: float) -> ButterworthFilter:
    return ButterworthFilter(cfg.butterworth.order, cfg.butterworth.cutoff_hz, rate_hz)


register("filter", "butterworth", ButterworthParams, _build, "SPEC §3.4")
