"""Sensor zeroing (rebias): average N still samples and check that the tool was really left alone.

SPEC §3.1: at the home pose, average N = 500 samples of each sensor and subtract that vector from
every later reading. :class:`BiasEstimator` does the averaging for a 6-axis wrench, a 3-axis force
or a 1-axis load cell, and says whether the result can be trusted (enough samples; per-axis
standard deviation below the stillness limits: a hand on the tool or a moving robot shows up as
scatter far above the sensor noise).

Rebias at any pose. With a gravity model known, the offset must be the *hand-free part that the
model does not explain*: ``offset = mean(raw - expected_gravity_wrench)``, where
``expected_gravity_wrench = model.expected_wrench(base_R_sensor)`` is the model's prediction of the
(already zeroed) reading. The controller then computes
``hand = model.compensate(raw - offset, base_R_sensor)``, which is zero on average at the rebias
pose and stays right at every other pose. Zeroing with the plain mean instead would build the
weight seen at that pose into the offset: a gravity-sized jump (up to 2 m g) in the compensated
wrench. Two equivalent ways:

* per sample: ``est.add(raw, expected_gravity_wrench=model.expected_wrench(R))``; then
  ``est.result().mean`` is the offset (robust to small pose changes while averaging; the
  stillness test then sees only what the model does not explain);
* after the fact: ``rebias_at_pose(mean_raw, model.expected_wrench(R))``.

At the home pose of the seed model the expected reading is zero, so both reduce to the seed's
plain average. The only change of the compensated wrench at the switch is the sensor drift since
the last zeroing (``RebiasResult.step``), which the controller may apply at once or ramp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # construction from config only
    from powersteer.core.params import BiasParams

__all__ = ["BiasEstimator", "BiasResult", "RebiasResult", "rebias_at_pose", "AXIS_NAMES"]

#: axis names by sensor dimension
AXIS_NAMES: dict[int, tuple[str, ...]] = {
    1: ("F",),
    3: ("Fx", "Fy", "Fz"),
    6: ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz"),
}


@dataclass(frozen=True)
class BiasResult:
    """Mean, per-axis standard deviation and the verdict of an averaging run."""

    mean: np.ndarray          # (dim,) the bias (offset) to subtract; NaN if no samples
    std: np.ndarray           # (dim,) per-axis sample standard deviation (ddof = 1); NaN if < 2 samples
    count: int                # samples averaged
    n_required: int           # N
    ok: bool
    verdict: str              # "ok", "not enough samples (k of N)", or "not still: ..."


class BiasEstimator:
    """Averages the first N samples (Welford's running mean and variance); later samples are ignored.

    ``dim`` is 6 (wrench [F, τ]), 3 (force) or 1 (load cell). Forces are judged against
    ``max_force_std_n``, torques against ``max_torque_std_nm``.
    """

    def __init__(
        self, n_samples: int, max_force_std_n: float, max_torque_std_nm: float, dim: int = 6
    ) -> None:
        if dim not in AXIS_NAMES:
            raise ValueError(f"BiasEstimator: dim = {dim!r}; use 6 (wrench), 3 (force) or 1 (load cell)")
        if not (isinstance(n_samples, int | np.integer) and n_samples >= 1):
            raise ValueError(f"BiasEstimator: n_samples = {n_samples!r} must be a whole number >= 1")
        for name, v in (("max_force_std_n", max_force_std_n), ("max_torque_std_nm", max_torque_std_nm)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"BiasEstimator: {name} = {v!r} must be > 0")
        self.n_samples = int(n_samples)
        self.dim = dim
        self.axis_names = AXIS_NAMES[dim]
        self.limits = np.array([max_force_std_n] * min(dim, 3) + [max_torque_std_nm] * max(dim - 3, 0))
        self.units = ("N",) * min(dim, 3) + ("N·m",) * max(dim - 3, 0)
        self.reset()

    @classmethod
    def from_config(cls, cfg: BiasParams, dim: int = 6) -> BiasEstimator:
        """From ``cfg.bias``."""
        return cls(cfg.samples, cfg.max_force_std_n, cfg.max_torque_std_nm, dim)

    def reset(self) -> None:
        self._count = 0
        self._mean = np.zeros(self.dim)
        self._m2 = np.zeros(self.dim)

    @property
    def count(self) -> int:
        return self._count

    @property
    def ready(self) -> bool:
        """N samples collected (the stillness verdict is separate: see :meth:`result`)."""
        return self._count >= self.n_samples

    def add(self, sample: np.ndarray, expected_gravity_wrench: np.ndarray | None = None) -> bool:
        """Add one reading (minus the model's expected hand-free reading, if given); returns ``ready``."""
        if self._count >= self.n_samples:
            return True
        x = np.asarray(sample, dtype=float).reshape(-1)
        if x.shape != (self.dim,):
            raise ValueError(f"BiasEstimator.add: expected {self.dim} values ({', '.join(self.axis_names)}), "
                             f"got shape {np.shape(sample)}")
        if expected_gravity_wrench is not None:
            e = np.asarray(expected_gravity_wrench, dtype=float).reshape(-1)
            if e.shape != (self.dim,):
                raise ValueError(f"BiasEstimator.add: expected_gravity_wrench must have {self.dim} values, "
                                 f"got shape {np.shape(expected_gravity_wrench)}")
            x = x - e
        if not np.all(np.isfinite(x)):
            raise ValueError(f"BiasEstimator.add: sample {self._count} is not finite ({x.tolist()}); "
                             "check the sensor link before zeroing")
        self._count += 1
        d = x - self._mean
        self._mean += d / self._count
        self._m2 += d * (x - self._mean)
        return self._count >= self.n_samples

    def result(self) -> BiasResult:
        k, n = self._count, self.n_samples
        mean = self._mean.copy() if k else np.full(self.dim, np.nan)
        std = np.sqrt(self._m2 / (k - 1)) if k >= 2 else np.full(self.dim, np.nan)
        if k < n:
            return BiasResult(mean, std, k, n, False, f"not enough samples ({k} of {n})")
        if n >= 2:
            bad = [i for i in range(self.dim) if std[i] > self.limits[i]]
            if bad:
                parts = ", ".join(f"{self.axis_names[i]} {std[i]:.3g} {self.units[i]} > "
                                  f"{self.limits[i]:.3g} {self.units[i]}" for i in bad)
                verdict = f"not still: std on axis {parts}; keep hands off the tool and the robot still"
                return BiasResult(mean, std, k, n, False, verdict)
        return BiasResult(mean, std, k, n, True, "ok")


@dataclass(frozen=True)
class RebiasResult:
    offset: np.ndarray   # subtract from raw readings from now on
    step: np.ndarray     # change of the compensated wrench caused by switching (= -drift); zeros if unknown


def rebias_at_pose(
    samples_mean: np.ndarray,
    expected_gravity_wrench: np.ndarray,
    current_offset: np.ndarray | None = None,
) -> RebiasResult:
    """The offset that zeroes the compensated wrench at this pose, given the model's expectation.

    ``samples_mean``: mean raw reading over hand-free samples at the pose; ``expected_gravity_wrench``:
    ``model.expected_wrench(base_R_sensor)`` at that pose. ``offset = samples_mean - expected``.
    With ``current_offset``, ``step = current_offset - offset`` is the change the compensated wrench
    sees when the controller switches (the drift since the last zeroing, with opposite sign).
    """
    m = np.asarray(samples_mean, dtype=float).reshape(-1)
    e = np.asarray(expected_gravity_wrench, dtype=float).reshape(-1)
    if m.shape != e.shape or m.shape[0] not in AXIS_NAMES:
        raise ValueError(f"rebias_at_pose: samples_mean {m.shape} and expected_gravity_wrench {e.shape} must "
                         "both have 6 (wrench), 3 (force) or 1 value(s)")
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(e))):
        raise ValueError("rebias_at_pose: samples_mean or expected_gravity_wrench is not finite")
    offset = m - e
    if current_offset is None:
        return RebiasResult(offset, np.zeros_like(offset))
    c = np.asarray(current_offset, dtype=float).reshape(-1)
    if c.shape != offset.shape:
        raise ValueError(f"rebias_at_pose: current_offset has shape {c.shape}, expected {offset.shape}")
    return RebiasResult(offset, c - offset)
