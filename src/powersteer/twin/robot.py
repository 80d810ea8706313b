"""What a UR controller does with ``speedl``/``stopl``/``movel``/``movej``, emulated on the twin's arm.

Each controller cycle (500 Hz e-Series, 125 Hz CB3):

* **speedl(xd, a)**: the commanded TCP twist (base frame; linear velocity of the TCP point, angular
  velocity as a base-frame vector, URScript manual) ramps toward the latched target with at most
  ``a`` m/s² on the linear part and ``a`` rad/s² on the angular part (URScript ``aRot='a'``), and is
  turned into joint velocities by damped least squares, ``qd = Jᵀ (J Jᵀ + λ² I)⁻¹ v``, with the
  damping switched on near singularities (λ² = λ_max² (1 − w/w₀)² below the manipulability
  w = sqrt(det J Jᵀ) threshold w₀; Nakamura & Hanafusa 1986). The Jacobian is that of the joint
  *reference*, as a position-controlled robot integrates its own reference.
* **Dead time**: a streamed ``speedl``/``stopl`` acts ``twin.robot.speedl_dead_cycles`` cycles after the
  cycle it reached the controller in (RTDE transport and the controller's own pipeline); ``movel``/``movej``
  act at once (they are blocking programs in the twin, used for posing).
* **Limits**: a joint reference beyond ±``joint_position_limit_rad`` or a joint speed beyond
  ``joint_speed_limit_rps`` raises a protective stop (robot not running, joints decelerate to rest,
  commands refused until :meth:`unlock_protective_stop`).
* **movel / movej**: trapezoidal profiles in sim time (straight line + slerp / joint space).

Between cycles the joint reference is integrated at the physics rate by the MJCF's servo actuators
(integrator dynamics: ctrl = qd_ref, activation = q_ref, force = kp (q_ref − q) − kv qd), to which
:class:`powersteer.twin.Twin` adds the ``kv·qd_ref`` velocity feed-forward; gravity of the arm and
the payload is compensated through the joints (MuJoCo ``actuatorgravcomp``), as a UR controller
does with its configured payload. Coriolis terms are left to the servo (small at hand-guiding
speeds).
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

import mujoco
import numpy as np

if TYPE_CHECKING:  # the root schema, for annotations only
    from powersteer.config import Config
from powersteer.twin.world import World, rotation_error, rotvec_to_matrix

__all__ = ["UrControllerEmulation", "trapezoid"]


def trapezoid(distance: float, vmax: float, amax: float) -> tuple[float, float, float]:
    """Trapezoidal (or triangular) profile: (duration, peak speed, acceleration time)."""
    if distance <= 0.0:
        return 0.0, 0.0, 0.0
    if distance <= vmax * vmax / amax:
        ta = math.sqrt(distance / amax)
        return 2.0 * ta, amax * ta, ta
    ta = vmax / amax
    return distance / vmax + ta, vmax, ta


def _profile(
    t: float, duration: float, vpeak: float, ta: float, amax: float, dist: float
) -> tuple[float, float]:
    """Position and speed along a trapezoid at time t (clamped to [0, duration])."""
    if duration <= 0.0 or dist <= 0.0:
        return dist, 0.0
    t = min(max(t, 0.0), duration)
    if t < ta:
        return 0.5 * amax * t * t, amax * t
    tc = duration - ta
    if t <= tc:
        return 0.5 * amax * ta * ta + vpeak * (t - ta), vpeak
    tr = duration - t
    return dist - 0.5 * amax * tr * tr, amax * tr


class UrControllerEmulation:
    """Joint-reference generator of an emulated UR controller (see module docstring)."""

    def __init__(self, world: World, cfg: Config, q0: np.ndarray):
        rc = cfg.twin.robot
        self.world = world
        self.model = world.model
        self.kin = mujoco.MjData(world.model)  # kinematics of the reference
        self._kin_q6 = self.kin.qpos[:6]       # a view into its fixed buffer
        cyc = rc.cycle_hz or (500.0 if cfg.robot.generation == "e-series" else 125.0)
        self.period_s = 1.0 / cyc
        self.q_limit = rc.joint_position_limit_rad
        self.qd_limit = rc.joint_speed_limit_rps
        self.lambda_max2 = rc.dls_lambda_max**2
        self.w0 = rc.dls_manipulability_threshold
        self.stop_decel = rc.protective_stop_decel_rps2
        self.max_accel = rc.max_tool_accel_mps2
        self.move_tol = rc.move_tolerance_m
        self.dead_cycles = int(rc.speedl_dead_cycles)
        #: streamed commands in flight: (index of the cycle that acts on it, kind, twist or None, accel)
        self._pending: deque = deque()
        self._cycle = 0  # index of the next controller cycle
        self.q_ref = np.array(q0, dtype=float)
        self.qd_ref = np.zeros(6)
        self.v_cmd = np.zeros(6)
        self.v_target = np.zeros(6)
        self.accel = 1.0
        self._at_target = True
        self.mode = "idle"  # idle | speed | movel | movej | protective_stop
        self.running = True
        self.status = "ok"
        self.manipulability = 0.0
        self._jac = np.zeros((6, self.model.nv))  # [translational; rotational] rows, all dofs
        self._jacp, self._jacr = self._jac[:3], self._jac[3:]  # contiguous row blocks for mj_jacSite
        self._J = np.zeros((6, 6))
        self._L = np.zeros((6, 6))  # J Jᵀ, factorised in place
        self._x6 = np.zeros(6)
        self._move: dict = {}
        self._t = 0.0
        self._update_kinematics()

    # ---------------------------------------------------------------- commands
    def _check_twist(self, twist: np.ndarray, name: str) -> np.ndarray:
        v = np.array(twist, dtype=float).reshape(-1)  # a copy: the caller may reuse its array
        if v.shape != (6,):
            raise ValueError(
                f"{name}: expected a 6-vector [vx, vy, vz, wx, wy, wz] (base frame), got shape {v.shape}"
            )
        if not math.isfinite(math.fsum(v.tolist())):
            raise ValueError(f"{name}: twist contains NaN/inf: {v}; send a finite twist or speed_stop()")
        return v

    def _check_accel(self, a: float, name: str) -> float:
        a = float(a)
        if not (math.isfinite(a) and 0.0 < a <= self.max_accel):
            raise ValueError(f"{name}: acceleration {a} must be in (0, {self.max_accel}] (m/s², rad/s²)")
        return a

    def speedl(self, twist_base: np.ndarray, accel: float) -> bool:
        v = self._check_twist(twist_base, "speedl")
        a = self._check_accel(accel, "speedl")
        if not self.running:
            return False
        if self.dead_cycles:
            self._pending.append((self._cycle + self.dead_cycles, "speedl", v, a))
        else:
            self._apply_speedl(v, a)
        return True

    def _apply_speedl(self, v: np.ndarray, a: float) -> None:
        if self.mode in ("movel", "movej"):
            self._move = {}
        self.mode = "speed"
        self.v_target = v
        self.accel = a
        self._at_target = False

    def speed_stop(self, decel: float) -> bool:
        a = self._check_accel(decel, "speed_stop")
        if not self.running:
            return False
        if self.dead_cycles:
            self._pending.append((self._cycle + self.dead_cycles, "stop", None, a))
        else:
            self._apply_stop(a)
        return True

    def _apply_stop(self, a: float) -> None:
        if self.mode in ("movel", "movej"):
            # stop along the path: keep the current Cartesian velocity as the ramp start
            self.mode = "speed"
            self._move = {}
        self.v_target = np.zeros(6)
        self.accel = a
        self._at_target = False
        if self.mode == "idle":
            self.mode = "speed"

    def _apply_pending(self) -> None:
        """Act on the streamed commands due in this cycle (in the order they were sent)."""
        q, c = self._pending, self._cycle
        while q and q[0][0] <= c:
            _, kind, v, a = q.popleft()
            if not self.running:
                continue  # a protective stop came in between: the controller refuses it
            if kind == "speedl":
                self._apply_speedl(v, a)
            else:
                self._apply_stop(a)

    def start_movel(self, pose6: np.ndarray, speed: float, accel: float) -> None:
        pose = np.asarray(pose6, dtype=float).reshape(-1)
        if pose.shape != (6,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"movel: pose must be a finite 6-vector (x, y, z, rx, ry, rz), got {pose6!r}")
        speed, accel = float(speed), self._check_accel(accel, "movel")
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"movel: speed {speed} must be > 0 (m/s)")
        self._require_running("movel")
        self._pending.clear()  # a program replaces the stream
        p0, R0 = self.ref_tcp()
        R1 = rotvec_to_matrix(pose[3:])
        dp = pose[:3] - p0
        w = rotation_error(R1, R0)  # base-frame rotation vector R0 -> R1
        d_lin, d_ang = float(np.linalg.norm(dp)), float(np.linalg.norm(w))
        # the longer of the linear (m) and angular (rad) moves, both at (speed, accel), sets the time
        d_dom = max(d_lin, d_ang)
        T, vp, ta = trapezoid(d_dom, speed, accel)
        self._move = dict(kind="movel", t0=self._t, T=T, vp=vp, ta=ta, a=accel, dist=d_dom,
                          p0=p0, R0=R0, dp=dp, w=w, p1=pose[:3].copy(), R1=R1)
        self.mode = "movel"
        self.v_cmd = np.zeros(6)

    def start_movej(self, q6: np.ndarray, speed: float, accel: float) -> None:
        q1 = np.asarray(q6, dtype=float).reshape(-1)
        if q1.shape != (6,) or not np.all(np.isfinite(q1)):
            raise ValueError(f"movej: target must be a finite 6-vector of joint angles (rad), got {q6!r}")
        if np.any(np.abs(q1) > self.q_limit):
            raise ValueError(f"movej: target {q1} beyond the joint limits ±{self.q_limit:.4f} rad")
        speed, accel = float(speed), float(accel)
        if not (math.isfinite(speed) and 0.0 < speed <= self.qd_limit):
            raise ValueError(f"movej: speed {speed} must be in (0, {self.qd_limit:.4f}] rad/s")
        if not (math.isfinite(accel) and accel > 0.0):
            raise ValueError(f"movej: acceleration {accel} must be > 0 rad/s²")
        self._require_running("movej")
        self._pending.clear()
        dq = q1 - self.q_ref
        d = float(np.max(np.abs(dq)))
        T, vp, ta = trapezoid(d, speed, accel)
        self._move = dict(kind="movej", t0=self._t, T=T, vp=vp, ta=ta, a=accel, dist=d,
                          q0=self.q_ref.copy(), dq=dq, q1=q1)
        self.mode = "movej"
        self.v_cmd = np.zeros(6)

    def move_done(self) -> bool:
        return self.mode not in ("movel", "movej")

    def _require_running(self, name: str) -> None:
        if not self.running:
            raise ValueError(
                f"{name}: robot is not running ({self.status}); call unlock_protective_stop() first"
            )

    def unlock_protective_stop(self) -> None:
        self._pending.clear()
        self.running = True
        self.status = "ok"
        self.mode = "idle"
        self.v_cmd[:] = 0.0
        self.v_target[:] = 0.0
        self.qd_ref[:] = 0.0

    # ---------------------------------------------------------------- kinematics of the reference
    def _update_kinematics(self) -> None:
        m, k = self.model, self.kin
        self._kin_q6[:] = self.q_ref  # the arm joints are the first six (checked by the Twin)
        mujoco.mj_kinematics(m, k)
        mujoco.mj_comPos(m, k)

    def ref_tcp(self) -> tuple[np.ndarray, np.ndarray]:
        k, s = self.kin, self.world.site_tcp
        return k.site_xpos[s].copy(), k.site_xmat[s].reshape(3, 3).copy()

    def _jacobian(self) -> np.ndarray:
        """6x6 TCP Jacobian [linear; angular] (base frame) at the joint reference."""
        mujoco.mj_jacSite(self.model, self.kin, self._jacp, self._jacr, self.world.site_tcp)
        J = self._J
        J[:] = self._jac[:, :6]
        return J

    def _dls(self, v: np.ndarray) -> np.ndarray:
        """qd = Jᵀ (J Jᵀ + λ² I)⁻¹ v, λ² > 0 only below the manipulability threshold."""
        J = self._jacobian()
        JT = J.T
        # manipulability w = sqrt(det(J Jᵀ)) = product of the Cholesky diagonal (factorised in place)
        L = np.matmul(J, JT, out=self._L)
        mujoco.mju_cholFactor(L, 0.0)
        w = math.prod(L.diagonal().tolist())
        self.manipulability = w
        if w < self.w0:
            L = J @ JT
            L += (self.lambda_max2 * (1.0 - w / self.w0) ** 2) * np.eye(6)
            mujoco.mju_cholFactor(L, 0.0)
        x = self._x6
        mujoco.mju_cholSolve(x, L, v)
        return JT @ x

    # ---------------------------------------------------------------- cycle
    def tick(self, t: float) -> None:
        """One controller cycle at time t: choose qd_ref for the next period."""
        self._t = t
        if self._pending:
            self._apply_pending()
        self._cycle += 1
        self._update_kinematics()
        T = self.period_s
        if self.mode == "protective_stop":
            step = self.stop_decel * T
            self.qd_ref = np.sign(self.qd_ref) * np.maximum(np.abs(self.qd_ref) - step, 0.0)
            return
        if self.mode == "idle":
            self.qd_ref[:] = 0.0
            return
        if self.mode == "movej":
            mv = self._move
            s, sd = _profile(t - mv["t0"], mv["T"], mv["vp"], mv["ta"], mv["a"], mv["dist"])
            f = 1.0 / mv["dist"] if mv["dist"] > 0 else 0.0
            self.q_ref = mv["q0"] + mv["dq"] * (s * f)
            self.qd_ref = mv["dq"] * (sd * f)
            self._update_kinematics()
            if t - mv["t0"] >= mv["T"]:
                self.q_ref = mv["q1"].copy()
                self.qd_ref[:] = 0.0
                self.mode = "idle"
                self._move = {}
            return
        if self.mode == "movel":
            v = self._movel_twist(t)
        else:
            v = self._ramp_twist()
        qd = self._dls(v)
        self._check_limits(qd)
        if self.mode != "protective_stop":
            self.qd_ref = qd
            self.v_cmd = v

    def _ramp_twist(self) -> np.ndarray:
        """Move v_cmd toward v_target by at most accel·T (linear and angular parts separately)."""
        if self._at_target:
            return self.v_cmd
        tgt, cur = self.v_target.tolist(), self.v_cmd.tolist()
        step = self.accel * self.period_s
        out = []
        done = True
        for lo in (0, 3):
            c0, c1, c2 = cur[lo:lo + 3]
            d0, d1, d2 = tgt[lo] - c0, tgt[lo + 1] - c1, tgt[lo + 2] - c2
            n = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if n <= step:
                out += tgt[lo:lo + 3]
            else:
                f = step / n
                out += (c0 + d0 * f, c1 + d1 * f, c2 + d2 * f)
                done = False
        self._at_target = done
        return np.array(out)

    def _movel_twist(self, t: float) -> np.ndarray:
        mv = self._move
        tau = t - mv["t0"]
        s, sd = _profile(tau, mv["T"], mv["vp"], mv["ta"], mv["a"], mv["dist"])
        f = 1.0 / mv["dist"] if mv["dist"] > 0 else 0.0
        p_path = mv["p0"] + mv["dp"] * (s * f)
        R_path = rotvec_to_matrix(mv["w"] * (s * f)) @ mv["R0"]
        p, R = self.ref_tcp()
        gain = 0.2 / self.period_s  # pull the reference back onto the path within ~5 cycles
        v = np.concatenate((mv["dp"] * (sd * f) + gain * (p_path - p),
                            mv["w"] * (sd * f) + gain * rotation_error(R_path, R)))
        if tau >= mv["T"]:
            err = float(np.linalg.norm(mv["p1"] - p))
            ang = float(np.linalg.norm(rotation_error(mv["R1"], R)))
            if err < self.move_tol and ang < self.move_tol * 10.0:
                self.mode = "idle"
                self._move = {}
                self.v_cmd[:] = 0.0
                return np.zeros(6)
        return v

    def _check_limits(self, qd: np.ndarray) -> None:
        qdl = qd.tolist()
        if max(map(abs, qdl)) > self.qd_limit:
            j = max(range(6), key=lambda i: abs(qdl[i]))
            self._protective_stop(
                f"protective stop: joint {j} speed {abs(qdl[j]):.3f} rad/s exceeds {self.qd_limit:.3f} rad/s"
            )
            return
        T = self.period_s
        q0, q1, q2, q3, q4, q5 = self.q_ref.tolist()
        v0, v1, v2, v3, v4, v5 = qdl
        q_next = (q0 + v0 * T, q1 + v1 * T, q2 + v2 * T, q3 + v3 * T, q4 + v4 * T, q5 + v5 * T)
        if max(map(abs, q_next)) > self.q_limit:
            j = max(range(6), key=lambda i: abs(q_next[i]))
            self._protective_stop(
                f"protective stop: joint {j} position {q_next[j]:.3f} rad beyond ±{self.q_limit:.3f} rad"
            )

    def _protective_stop(self, why: str) -> None:
        self.mode = "protective_stop"
        self.running = False
        self.status = why
        self.v_cmd[:] = 0.0
        self.v_target[:] = 0.0
        self._move = {}
        # qd_ref keeps its last value and decelerates in the following cycles



def pose_from_site(xpos: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    """UR pose (x, y, z, rx, ry, rz) from a site's position and rotation matrix."""
    return np.array(pose_list_from_site(xpos, xmat))


def pose_list_from_site(xpos: np.ndarray, xmat: np.ndarray, quat: np.ndarray | None = None) -> list[float]:
    """:func:`pose_from_site` as a list of floats (the same values); ``quat``: an optional (4,) scratch buffer."""
    q = np.empty(4) if quat is None else quat
    mujoco.mju_mat2Quat(q, xmat)
    w, x, y, z = q.tolist()
    # the rotation vector of the unit quaternion (w, x, y, z), angle in [0, pi] (as world.quat_to_rotvec)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    out = xpos.tolist()
    if s < 1e-12:
        out += (2.0 * x, 2.0 * y, 2.0 * z)
    else:
        f = 2.0 * math.atan2(s, w) / s
        out += (x * f, y * f, z * f)
    return out
