"""Admittance laws: a hand wrench in the base frame becomes a commanded TCP twist.

Every law maps ``wrench_base = [Fx, Fy, Fz, Tx, Ty, Tz]`` (N, N·m, base frame) to
``twist_base = [vx, vy, vz, wx, wy, wz]`` (m/s, rad/s, base frame), axis by axis:

    law = make_law(cfg.law)
    twist_base = law(wrench_base, dt)      # dt: seconds since the previous call (> 0)
    law.reset()                            # forget internal state (after a fault, on re-arm)

The input may be any sequence of six numbers (a numpy array, a tuple); the output is a new
float64 numpy array of shape (6,). NaN/inf inputs propagate to the output (the safety supervisor
catches them); a law never raises on them. Stateless laws ignore ``dt``.

Laws (``LawParams.kind``):

* ``deadband`` — the seed's piecewise-linear law (SPEC §3.6 eq. 10), per axis
  ``v = 0`` if ``|F| <= eta`` else ``v = sgn(F)·alpha·(|F| - eta)``.
* ``sigmoid`` — the Finocchi-style comparison law (SPEC §3.6). Two documented forms:
  ``logistic`` (default): ``v = sgn(F)·v_max·(s((|F| - c)/w) - s(-c/w)) / (1 - s(-c/w))`` with the
  logistic ``s(x) = 1/(1 + exp(-x))``, centre ``c`` and width ``w``. It is odd, continuous, zero at
  zero with a small slope there (a soft deadband: the non-linearity at the 0 m/s crossing the seed
  saw in its Fig. 21), monotone, and saturates at ``v_max`` — so it undershoots the linear law for
  large forces.  ``tanh``: ``v = v_max·tanh(F/scale)``.
* ``mass_damper`` — the ros2_control admittance form ``M dv/dt + D v = F`` per axis, with the
  damping ``D`` set directly and no stiffness. The wrench is held constant over each step (zero-order
  hold) and the ODE is integrated exactly: ``v_k = a v_{k-1} + (1 - a) F/D`` with ``a = exp(-dt D/M)``;
  its step response is ``F/D (1 - exp(-t D/M))`` at every sample, and the steady state is ``F/D``.

With ``angular_enabled = False`` the angular half of the twist is always zero.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from powersteer.core.params import LawParams

__all__ = ["AdmittanceLaw", "DeadbandLaw", "SigmoidLaw", "MassDamperLaw", "make_law"]


def _six(x: Sequence[float] | np.ndarray, name: str) -> list[float]:
    """Six plain floats from a numpy array or a sequence, or a ValueError naming the problem."""
    try:
        v = x.tolist() if isinstance(x, np.ndarray) else [float(e) for e in x]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected 6 numbers [Fx, Fy, Fz, Tx, Ty, Tz], got {x!r}") from None
    if len(v) != 6:
        raise ValueError(f"{name}: expected 6 numbers [Fx, Fy, Fz, Tx, Ty, Tz], got {len(v)} ({x!r})")
    return v


class AdmittanceLaw:
    """Common interface: ``law(wrench_base, dt) -> twist_base`` and ``reset()``."""

    #: whether torques produce angular velocity
    angular_enabled: bool

    def __call__(self, wrench_base: Sequence[float] | np.ndarray, dt: float) -> np.ndarray:
        return np.array(self.twist_list(_six(wrench_base, "wrench_base"), dt))

    def twist_list(self, w: list[float], dt: float) -> list[float]:
        """The law on six plain floats (the controller's hot path; no validation of ``w``)."""
        raise NotImplementedError

    def reset(self) -> None:
        """Forget internal state (no-op for stateless laws)."""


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


def make_law(cfg: LawParams) -> AdmittanceLaw:
    """The law selected by ``cfg.kind``, built from its section of the configuration."""
    if cfg.kind == "deadband":
        d = cfg.deadband
        return DeadbandLaw(d.alpha_lin, d.eta_force_n, d.alpha_ang, d.eta_torque_nm, cfg.angular_enabled)
    if cfg.kind == "sigmoid":
        s = cfg.sigmoid
        return SigmoidLaw(
            s.form,
            v_max=(s.v_max_mps,) * 3 + (s.omega_max_rps,) * 3,
            scale=(s.force_scale_n,) * 3 + (s.torque_scale_nm,) * 3,
            center=(s.force_center_n,) * 3 + (s.torque_center_nm,) * 3,
            width=(s.force_width_n,) * 3 + (s.torque_width_nm,) * 3,
            angular_enabled=cfg.angular_enabled,
        )
    if cfg.kind == "mass_damper":
        m = cfg.mass_damper
        return MassDamperLaw(
            (*m.mass_kg, *m.inertia_kgm2),
            (*m.damping_ns_per_m, *m.damping_nms_per_rad),
            cfg.angular_enabled,
        )
    raise ValueError(f"law.kind = {cfg.kind!r}: choose 'deadband', 'sigmoid' or 'mass_damper'")
