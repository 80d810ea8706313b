"""The ros2_control admittance form ``M dv/dt + D v = F`` per axis, no stiffness, exact zero-order-hold steps."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from powersteer.core.laws.base import AdmittanceLaw
from powersteer.core.registry import register
from powersteer.core.schema import F, PosVec3, Section

__all__ = ["MassDamperParams", "MassDamperLaw"]


class MassDamperParams(Section):
    mass_kg: PosVec3 = F(
        (0.5, 0.5, 0.5),
        "ros2_control admittance form M dv/dt + D v = F; small M (time constant M/D = 6 ms) keeps coasting short",
    )
    damping_ns_per_m: PosVec3 = F(
        (80.0, 80.0, 80.0), "1/alpha = 80 N·s/m: the seed's apparent damping (literature.md §3.1)"
    )
    inertia_kgm2: PosVec3 = F((0.005, 0.005, 0.005), "angular virtual inertia (r = 0.1 m scaling of mass)")
    damping_nms_per_rad: PosVec3 = F((2.5, 2.5, 2.5), "1/alpha_ang = 2.5 N·m·s/rad (the deadband law's angular gain)")


class MassDamperLaw(AdmittanceLaw):
    """ros2_control admittance form ``M dv/dt + D v = F`` per axis, exact zero-order-hold steps.

    ``v_k = a·v_{k-1} + (1 - a)·F_k/D`` with ``a = exp(-dt·D/M)``. A non-finite wrench gives a NaN
    twist and leaves the state untouched, so one bad sample does not poison later cycles.
    """

    def __init__(
        self,
        mass: Sequence[float],
        damping: Sequence[float],
        angular_enabled: bool = True,
    ) -> None:
        self.mass = [float(x) for x in mass]
        self.damping = [float(x) for x in damping]
        for name in ("mass", "damping"):
            vals = getattr(self, name)
            if len(vals) != 6 or any(not (x > 0 and math.isfinite(x)) for x in vals):
                raise ValueError(f"mass-damper law: {name} must be 6 positive finite numbers, got {vals}")
        self.angular_enabled = bool(angular_enabled)
        self._n = 6 if self.angular_enabled else 3
        self._rate = [d / m for d, m in zip(self.damping, self.mass, strict=True)]  # D/M, 1/s
        self._inv_d = [1.0 / d for d in self.damping]
        self._v = [0.0] * 6
        self._dt = -1.0
        self._a = [0.0] * 6

    @property
    def velocity(self) -> np.ndarray:
        """The current internal twist state."""
        return np.array(self._v)

    def reset(self) -> None:
        self._v = [0.0] * 6

    def twist_list(self, w: list[float], dt: float) -> list[float]:
        if dt != self._dt:
            if not (dt > 0.0 and math.isfinite(dt)):
                raise ValueError(f"mass-damper law: dt must be a positive finite time step in s, got {dt!r}")
            self._a = [math.exp(-dt * r) for r in self._rate]
            self._dt = dt
        a, inv_d, v = self._a, self._inv_d, self._v
        new = [0.0] * 6
        for i in range(self._n):
            new[i] = a[i] * v[i] + (1.0 - a[i]) * w[i] * inv_d[i]
        if not math.isfinite(sum(new)):
            return [math.nan] * 6
        self._v = new
        return list(new)


def build(m: MassDamperParams, angular_enabled: bool) -> MassDamperLaw:
    return MassDamperLaw((*m.mass_kg, *m.inertia_kgm2), (*m.damping_ns_per_m, *m.damping_nms_per_rad), angular_enabled)


register("law", "mass_damper", MassDamperParams, build, source="peers.md §1 (ros2_control admittance)")
