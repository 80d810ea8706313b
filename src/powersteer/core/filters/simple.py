"""Pass-through and series composition of streaming filters."""

from __future__ import annotations

import math

import numpy as np

from powersteer.core.filters.base import StreamFilter, check_measurement
from powersteer.core.registry import register

__all__ = ["PassThrough", "Series"]





_INF = math.inf


class PassThrough(StreamFilter):
    """No filtering: ``value`` is the last measurement (``z0`` or zero before the first)."""

    __slots__ = ("_z",)
    kind = "none"

    def __init__(self, nominal_period_s: float) -> None:
        super().__init__(nominal_period_s)
        self.reset()

    def reset(self, z0: np.ndarray | None = None) -> None:
        self._z = np.zeros(3) if z0 is None else check_measurement(z0)[0]

    def predict(self, dt: float) -> None:
        if not 0.0 < dt < _INF:
            raise self._bad_dt(dt)

    def update(self, z: np.ndarray) -> None:
        self._z = check_measurement(z)[0]

    @property
    def value(self) -> np.ndarray:
        return self._z.copy()


class Series(StreamFilter):
    """``first`` then ``second`` in series: each measurement goes through ``first``, whose output is
    the measurement of ``second``; predictions go to ``second`` (``first`` only holds between
    samples in the filters used here). ``value`` is ``second.value``."""

    __slots__ = ("first", "second", "kind")

    def __init__(self, first: StreamFilter, second: StreamFilter, kind: str = "series") -> None:
        super().__init__(second.nominal_period_s)
        self.first = first
        self.second = second
        self.kind = kind

    def reset(self, z0: np.ndarray | None = None) -> None:
        self.first.reset(z0)
        self.second.reset(z0)

    def predict(self, dt: float) -> None:
        self.first.predict(dt)
        self.second.predict(dt)

    def update(self, z: np.ndarray) -> None:
        self.first.update(z)
        self.second.update(self.first.value)

    @property
    def value(self) -> np.ndarray:
        return self.second.value

    def value_list(self) -> list[float]:
        return self.second.value_list()


register("filter", "none", None, lambda cfg, channel, rate_hz: PassThrough(1.0 / rate_hz), "no filtering")
