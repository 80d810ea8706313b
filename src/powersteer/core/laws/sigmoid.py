"""The Finocchi-style saturating law (SPEC §3.6): a shifted logistic in ``|F|`` or ``v_max·tanh(F/scale)``."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

from powersteer.core.laws.base import AdmittanceLaw
from powersteer.core.registry import register
from powersteer.core.schema import F, Section

__all__ = ["SigmoidParams", "SigmoidLaw"]


class SigmoidParams(Section):
    form: Literal["logistic", "tanh"] = F(
        "logistic",
        "SPEC §3.6: the seed's sigmoid undershoots the linear law and is non-linear at the 0 m/s crossing; "
        "a shifted logistic in |F| (literature.md §1 hypothesis, offset so v(0) = 0) does both; 'tanh' is "
        "v = v_max·tanh(F / force_scale_n)",
    )
    v_max_mps: float = F(
        0.15, "Finocchi-style sigmoid; parameters not in the seed (SPEC §3.6): saturation speed", gt=0.0
    )
    force_scale_n: float = F(
        6.0, "tanh form: v = v_max·tanh(F / scale) reaches 0.76 v_max at F = scale (assumed)", gt=0.0
    )
    omega_max_rps: float = F(0.5, "angular counterpart of v_max (assumed)", gt=0.0)
    torque_scale_nm: float = F(0.6, "angular counterpart of force_scale_n at r = 0.1 m (assumed)", gt=0.0)
    force_center_n: float = F(
        8.0,
        "logistic form: half of v_max at |F| ≈ center; 8 N with width 2 N stays under the seed's linear law "
        "for |F| > 1.2 N (assumed; the seed gives no numbers)",
        gt=0.0,
    )
    force_width_n: float = F(2.0, "logistic form: width k⁻¹ of the logistic in force (assumed)", gt=0.0)
    torque_center_nm: float = F(
        0.8, "logistic form: angular counterpart of force_center_n at r = 0.1 m (assumed)", gt=0.0
    )
    torque_width_nm: float = F(
        0.2, "logistic form: angular counterpart of force_width_n at r = 0.1 m (assumed)", gt=0.0
    )


class SigmoidLaw(AdmittanceLaw):
    """Finocchi-style saturating law (SPEC §3.6); ``form`` is ``"logistic"`` or ``"tanh"``.

    logistic: ``v = sgn(F)·v_max·(s((|F| - c)/w) - s(-c/w)) / (1 - s(-c/w))``;
    tanh:     ``v = v_max·tanh(F/scale)``.
    """

    def __init__(
        self,
        form: str,
        v_max: Sequence[float],
        scale: Sequence[float],
        center: Sequence[float],
        width: Sequence[float],
        angular_enabled: bool = True,
    ) -> None:
        if form not in ("logistic", "tanh"):
            raise ValueError(f"sigmoid law: form must be 'logistic' or 'tanh', got {form!r}")
        self.form = form
        self.v_max = [float(x) for x in v_max]
        self.scale = [float(x) for x in scale]
        self.center = [float(x) for x in center]
        self.width = [float(x) for x in width]
        for name in ("v_max", "scale", "center", "width"):
            vals = getattr(self, name)
            if len(vals) != 6 or any(not (x > 0 and math.isfinite(x)) for x in vals):
                raise ValueError(f"sigmoid law: {name} must be 6 positive finite numbers, got {vals}")
        self.angular_enabled = bool(angular_enabled)
        self._n = 6 if self.angular_enabled else 3
        # logistic offset s0 = s(-c/w) and normalisation 1/(1 - s0), so that v(0) = 0 and v(inf) = v_max
        self._s0 = [1.0 / (1.0 + math.exp(c / w)) for c, w in zip(self.center, self.width, strict=True)]
        self._gain = [vm / (1.0 - s0) for vm, s0 in zip(self.v_max, self._s0, strict=True)]

    def twist_list(self, w: list[float], dt: float) -> list[float]:
        out = [0.0] * 6
        if self.form == "tanh":
            for i in range(self._n):
                out[i] = self.v_max[i] * math.tanh(w[i] / self.scale[i])
        else:
            c, wd, s0, g = self.center, self.width, self._s0, self._gain
            for i in range(self._n):
                f = w[i]
                x = (abs(f) - c[i]) / wd[i]
                # exp overflows below x = -709; NaN must reach the output, so test "not below"
                s = 0.0 if x < -700.0 else 1.0 / (1.0 + math.exp(-x))
                out[i] = math.copysign(g[i] * (s - s0[i]), f)
        return out


def build(s: SigmoidParams, angular_enabled: bool) -> SigmoidLaw:
    return SigmoidLaw(
        s.form,
        v_max=(s.v_max_mps,) * 3 + (s.omega_max_rps,) * 3,
        scale=(s.force_scale_n,) * 3 + (s.torque_scale_nm,) * 3,
        center=(s.force_center_n,) * 3 + (s.torque_center_nm,) * 3,
        width=(s.force_width_n,) * 3 + (s.torque_width_nm,) * 3,
        angular_enabled=angular_enabled,
    )


register("law", "sigmoid", SigmoidParams, build, source="SPEC §3.6 (Finocchi comparison)")
