"""The sonographer's hand: a spring-damper between an intended hand pose and the handle on the housing.

Force on the handle (base frame):

    F = K s ⊙ (p_target − p_handle) + D s ⊙ (v_target − v_handle) + f_ff − g_c (F_set − F_contact) e_z

where K is the hand stiffness, D its damping, s a per-axis scale (0 on an axis the hand does not
hold by position), f_ff a feed-forward push and the last term the sonographer regulating the
contact force (pushing harder along −z while the contact force F_contact is below the set-point
F_set). |F| is clipped to ``max_force_n``. Torque about the handle:
τ = K_r rotvec(R_target R_handleᵀ) − D_r ω_handle. With ``grip`` off the hand exerts nothing.
The hand leads and the robot follows: a target that moves ahead of the handle pulls the handle
through the spring.

The intent is set once per control cycle (:meth:`OperatorModel.set_intent`); the wrench is
evaluated every physics step (:meth:`OperatorModel.wrench`) in plain floats, as it runs at 2 kHz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from powersteer.twin.params import OperatorParams

__all__ = ["HandIntent", "OperatorModel"]


def _frozen(*values: float) -> np.ndarray:
    a = np.array(values, dtype=float)
    a.flags.writeable = False
    return a


_ZERO3 = _frozen(0.0, 0.0, 0.0)
_ONE3 = _frozen(1.0, 1.0, 1.0)


@dataclass(slots=True)
class HandIntent:
    """What the hand wants at one instant (base frame)."""

    grip: bool = False
    target_pos: np.ndarray | None = None          # handle position target; None: no spring (force only)
    target_vel: np.ndarray = field(default_factory=lambda: _ZERO3)  # defaults: shared read-only arrays
    target_R: np.ndarray | None = None            # None: no torsional spring
    stiffness_scale: np.ndarray = field(default_factory=lambda: _ONE3)
    force_ff: np.ndarray = field(default_factory=lambda: _ZERO3)
    contact_setpoint_n: float | None = None       # regulate the contact force to this (palpation/scan)
    stiffness_n_per_m: float | None = None        # override of operator.stiffness_n_per_m


class OperatorModel:
    def __init__(self, cfg: OperatorParams):
        self.cfg = cfg
        self.grip = False
        self.force = np.zeros(3)    # last applied, at the handle, base frame
        self.torque = np.zeros(3)
        self._ks = (0.0, 0.0, 0.0)
        self._ds = (0.0, 0.0, 0.0)
        self._tp: tuple[float, float, float] | None = None
        self._tv = (0.0, 0.0, 0.0)
        self._ff = (0.0, 0.0, 0.0)
        self._Rt: list[float] | None = None

    def set_intent(self, intent: HandIntent, contact_force_z_n: float) -> None:
        """Latch the intent for the coming control cycle.

        ``contact_force_z_n``: the phantom's push on the probe along +z (for the contact regulation).
        """
        c = self.cfg
        self.grip = bool(intent.grip)
        if not self.grip:
            self.force = np.zeros(3)
            self.torque = np.zeros(3)
            return
        k = c.stiffness_n_per_m if intent.stiffness_n_per_m is None else intent.stiffness_n_per_m
        s = intent.stiffness_scale.tolist()
        if intent.target_pos is None:
            self._tp = None
            self._ks = self._ds = (0.0, 0.0, 0.0)
        else:
            self._tp = intent.target_pos.tolist()
            self._ks = (k * s[0], k * s[1], k * s[2])
            dm = c.damping_ns_per_m
            self._ds = (dm * s[0], dm * s[1], dm * s[2])
        self._tv = intent.target_vel.tolist()
        ff = intent.force_ff.tolist()
        if intent.contact_setpoint_n is not None:
            ff[2] -= c.contact_gain * (intent.contact_setpoint_n - contact_force_z_n)
        self._ff = ff
        self._Rt = None if intent.target_R is None else intent.target_R.ravel().tolist()

    def wrench(self, p: list[float], v: list[float], R: list[float], w: list[float]) -> tuple[float, ...]:
        """(Fx, Fy, Fz, τx, τy, τz) on the handle, base frame, from the handle's position p, velocity v,
        rotation R (row-major 9) and angular velocity w. Zero when not gripping."""
        if not self.grip:
            return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        c = self.cfg
        ks, ds, tv, ff = self._ks, self._ds, self._tv, self._ff
        fx, fy, fz = ff
        if self._tp is not None:
            tp = self._tp
            fx += ks[0] * (tp[0] - p[0]) + ds[0] * (tv[0] - v[0])
            fy += ks[1] * (tp[1] - p[1]) + ds[1] * (tv[1] - v[1])
            fz += ks[2] * (tp[2] - p[2]) + ds[2] * (tv[2] - v[2])
        n = math.sqrt(fx * fx + fy * fy + fz * fz)
        if n > c.max_force_n:
            s = c.max_force_n / n
            fx, fy, fz = fx * s, fy * s, fz * s
        dr = c.torsional_damping_nms_per_rad
        tx, ty, tz = -dr * w[0], -dr * w[1], -dr * w[2]
        Rt = self._Rt
        if Rt is not None:
            # E = Rt Rᵀ, E_ij = sum_k Rt[i,k] R[j,k]; the rotation vector from its skew part and trace
            a0, a1, a2, a3, a4, a5, a6, a7, a8 = Rt
            b0, b1, b2, b3, b4, b5, b6, b7, b8 = R
            e01 = a0 * b3 + a1 * b4 + a2 * b5
            e02 = a0 * b6 + a1 * b7 + a2 * b8
            e10 = a3 * b0 + a4 * b1 + a5 * b2
            e12 = a3 * b6 + a4 * b7 + a5 * b8
            e20 = a6 * b0 + a7 * b1 + a8 * b2
            e21 = a6 * b3 + a7 * b4 + a8 * b5
            tr = (a0 * b0 + a1 * b1 + a2 * b2) + (a3 * b3 + a4 * b4 + a5 * b5) + (a6 * b6 + a7 * b7 + a8 * b8)
            vx, vy, vz = 0.5 * (e21 - e12), 0.5 * (e02 - e20), 0.5 * (e10 - e01)
            sn = math.sqrt(vx * vx + vy * vy + vz * vz)
            if sn > 1e-12:
                f = c.torsional_stiffness_nm_per_rad * math.atan2(sn, 0.5 * (tr - 1.0)) / sn
                tx, ty, tz = tx + f * vx, ty + f * vy, tz + f * vz
        return (fx, fy, fz, tx, ty, tz)
