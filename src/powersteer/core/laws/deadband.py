"""The seed's deadband law (SPEC §3.6 eq. 10): ``v = 0`` if ``|F| <= eta`` else ``sgn(F)·alpha·(|F| - eta)``."""

from __future__ import annotations

import math
from collections.abc import Sequence

from powersteer.core.laws.base import AdmittanceLaw
from powersteer.core.registry import register
from powersteer.core.schema import F, NonNegVec3, PosVec3, Section

__all__ = ["DeadbandParams", "DeadbandLaw"]


class DeadbandParams(Section):
    alpha_lin: PosVec3 = F((0.0125, 0.0125, 0.0125), "SPEC §3.6: alpha = 0.0125 (m/s)/N for x, y, z")
    eta_force_n: NonNegVec3 = F((0.95, 0.95, 0.25), "SPEC §3.6: eta = 0.95 N (x, y), 0.25 N (z)")
    alpha_ang: PosVec3 = F(
        (0.4, 0.4, 0.4),
        "not in the seed: matching the tip speed omega·r of a hand force F at an effective grip radius "
        "r = 0.18 m to the linear law gives alpha / r² ≈ 0.4 (rad/s)/(N·m); measured on the twin, palpation "
        "with probe-skin friction 0.2 stays stable up to 0.8 and oscillates at 1.25, so 0.4 keeps a 2x margin",
    )
    eta_torque_nm: NonNegVec3 = F(
        (0.17, 0.17, 0.17),
        "not in the seed: eta_torque = eta_xy · r with r = 0.18 m; above the wrist sensor's torque noise "
        "(max ~0.1 N·m at sigma 0.03 N·m)",
    )


class DeadbandLaw(AdmittanceLaw):
    """SPEC §3.6 eq. 10: ``v = 0`` inside ``|F| <= eta``, else ``sgn(F)·alpha·(|F| - eta)``."""

    def __init__(
        self,
        alpha_lin: Sequence[float],
        eta_force_n: Sequence[float],
        alpha_ang: Sequence[float],
        eta_torque_nm: Sequence[float],
        angular_enabled: bool = True,
    ) -> None:
        self.alpha = [float(a) for a in (*alpha_lin, *alpha_ang)]
        self.eta = [float(e) for e in (*eta_force_n, *eta_torque_nm)]
        if len(self.alpha) != 6 or len(self.eta) != 6:
            raise ValueError("deadband law: give 3 linear and 3 angular gains and thresholds")
        if any(not (a > 0 and math.isfinite(a)) for a in self.alpha):
            raise ValueError(f"deadband law: gains alpha must be positive and finite, got {self.alpha}")
        if any(not (e >= 0 and math.isfinite(e)) for e in self.eta):
            raise ValueError(f"deadband law: thresholds eta must be >= 0 and finite, got {self.eta}")
        self.angular_enabled = bool(angular_enabled)
        self._n = 6 if self.angular_enabled else 3

    def twist_list(self, w: list[float], dt: float) -> list[float]:
        out = [0.0] * 6
        alpha, eta = self.alpha, self.eta
        for i in range(self._n):
            f = w[i]
            m = abs(f) - eta[i]
            if not m <= 0.0:  # NaN falls through and propagates
                out[i] = math.copysign(alpha[i] * m, f)
        return out


def build(p: DeadbandParams, angular_enabled: bool) -> DeadbandLaw:
    return DeadbandLaw(p.alpha_lin, p.eta_force_n, p.alpha_ang, p.eta_torque_nm, angular_enabled)


register("law", "deadband", DeadbandParams, build, source="SPEC §3.6")
