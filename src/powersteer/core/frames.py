"""Rotations, poses and wrench transforms between the robot base, the TCP and the sensors.

Conventions (SPEC §3.2):

* ``a_R_b`` rotates vectors expressed in frame ``b`` into frame ``a``: ``v_a = a_R_b @ v_b``.
* ZYX Euler angles ``(z, y, x)`` are *intrinsic*: ``R = Rz(z) @ Ry(y) @ Rx(x)`` (rotate about z,
  then about the new y, then about the newest x). With this convention the three sensor presets
  of SPEC §3.2 give exactly the matrices listed there (checked in the tests).
* A UR pose is ``(x, y, z, rx, ry, rz)``: position in metres and a rotation vector (axis times
  angle, rad), both in the base frame; ``base_R_tcp = rotvec_to_matrix(pose[3:])``.
* A wrench is ``[Fx, Fy, Fz, Tx, Ty, Tz]`` (N, N·m).

The functions used every sensor sample (``rotvec_to_matrix``, ``rotate_wrench``,
``transport_wrench``) are closed forms on 3-vectors; nothing here calls scipy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

if TYPE_CHECKING:  # construction from config only
    from powersteer.core.params import FramesParams

__all__ = [
    "PRESETS",
    "PRESET_EULER_ZYX",
    "rot_x",
    "rot_y",
    "rot_z",
    "euler_zyx_to_matrix",
    "matrix_to_euler_zyx",
    "skew",
    "check_rotation",
    "rotvec_to_matrix",
    "rotvec_to_rows",
    "matrix_to_rotvec",
    "pose_to_matrix",
    "matrix_to_pose",
    "rotate_wrench",
    "transport_wrench",
    "tcp_R_sensor_from_home",
    "SensorMount",
]

# A rotation computed in float64 is orthonormal to ~1e-15; a matrix further than this from a
# rotation is a wrong input (a typo, a scaled or reflected matrix), not rounding.
_ROTATION_TOL = 1e-6
# Below this angle (rad) the Rodrigues coefficients are evaluated by their Taylor series;
# the first omitted terms are then below 1e-30.
_SMALL_ANGLE = 1e-6


# --------------------------------------------------------------------------------------------
# Elementary rotations and ZYX Euler angles
# --------------------------------------------------------------------------------------------
def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _exact_trig(a: float) -> tuple[float, float]:
    """cos and sin, snapped to 0/±1 where ``a`` is a multiple of pi/2 to rounding.

    ``math.cos(math.pi / 2)`` is 6.1e-17, not 0; snapping makes the SPEC presets exact.
    """
    c, s = math.cos(a), math.sin(a)
    vals = []
    for v in (c, s):
        r = round(v)
        vals.append(float(r) if abs(v - r) < 1e-15 else v)
    return vals[0], vals[1]


def euler_zyx_to_matrix(z: float, y: float, x: float) -> np.ndarray:
    """``R = Rz(z) @ Ry(y) @ Rx(x)`` (intrinsic ZYX; scipy's ``from_euler("ZYX", [z, y, x])``)."""
    for name, v in (("z", z), ("y", y), ("x", x)):
        if not math.isfinite(v):
            raise ValueError(f"euler_zyx_to_matrix: angle {name} = {v!r} is not finite; give angles in rad")
    cz, sz = _exact_trig(z)
    cy, sy = _exact_trig(y)
    cx, sx = _exact_trig(x)
    return np.array(
        [
            [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
            [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
            [-sy, cy * sx, cy * cx],
        ]
    )


def matrix_to_euler_zyx(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`euler_zyx_to_matrix`: ``(z, y, x)`` with ``y`` in [-pi/2, pi/2].

    At gimbal lock (``|y| = pi/2``, the Variense preset) only ``z ∓ x`` is defined; ``x = 0`` is
    returned, so the matrix round-trips but the angles may differ from those put in.
    """
    R = check_rotation(R, "matrix_to_euler_zyx")
    cy = math.hypot(R[0, 0], R[1, 0])
    y = math.atan2(-R[2, 0], cy)
    if cy > 1e-12:
        z = math.atan2(R[1, 0], R[0, 0])
        x = math.atan2(R[2, 1], R[2, 2])
    else:  # cos y = 0: R = Rz(z) Ry(±pi/2) with x folded into z
        z = math.atan2(-R[0, 1], R[1, 1])
        x = 0.0
    return z, y, x


#: SPEC §3.2 mounting rotations base_R_sensor at the home pose, as ZYX Euler angles (z, y, x).
PRESET_EULER_ZYX: dict[str, tuple[float, float, float]] = {
    "robotiq": (-math.pi / 2, 0.0, 0.0),
    "variense": (math.pi / 2, -math.pi / 2, 0.0),
    "honeywell": (0.0, math.pi, 0.0),
}

#: name -> base_R_sensor at the home pose (SPEC §3.2).
PRESETS: dict[str, np.ndarray] = {k: euler_zyx_to_matrix(*v) for k, v in PRESET_EULER_ZYX.items()}


# --------------------------------------------------------------------------------------------
# Checks and small helpers
# --------------------------------------------------------------------------------------------
def skew(v: Sequence[float] | np.ndarray) -> np.ndarray:
    """``[v]×``, the matrix with ``skew(v) @ u == cross(v, u)``."""
    x, y, z = (float(c) for c in v)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def check_rotation(R: object, name: str = "rotation") -> np.ndarray:
    """``R`` as a float (3, 3) array; ValueError unless it is a proper rotation (to 1e-6)."""
    try:
        A = np.asarray(R, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a 3x3 rotation matrix, got {R!r}") from None
    if A.shape != (3, 3):
        raise ValueError(f"{name}: expected a 3x3 rotation matrix, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{name}: the rotation matrix contains NaN or inf: {A.tolist()}")
    err = float(np.max(np.abs(A @ A.T - np.eye(3))))
    if err > _ROTATION_TOL:
        raise ValueError(
            f"{name}: not orthonormal (max |R Rᵀ - I| = {err:.3g}); give a rotation matrix, "
            "for example from euler_zyx_to_matrix or rotvec_to_matrix"
        )
    det = float(np.linalg.det(A))
    if det < 0:
        raise ValueError(f"{name}: determinant {det:.3g} < 0 is a reflection, not a rotation; flip one axis")
    return A


# --------------------------------------------------------------------------------------------
# Rotation vectors (UR pose) <-> matrices
# --------------------------------------------------------------------------------------------
def rotvec_to_matrix(r: Sequence[float] | np.ndarray) -> np.ndarray:
    """Rodrigues: ``R = cos θ I + (sin θ/θ) [r]× + ((1 - cos θ)/θ²) r rᵀ`` with θ = |r|.

    ``(1 - cos θ)/θ²`` is evaluated as ``2 sin²(θ/2)/θ²`` (no cancellation); below 1e-6 rad the
    coefficients come from their Taylor series. Closed form on three floats (hot path).
    """
    return np.array(rotvec_to_rows(float(r[0]), float(r[1]), float(r[2])))


def rotvec_to_rows(x: float, y: float, z: float) -> tuple[tuple[float, float, float], ...]:
    """:func:`rotvec_to_matrix` as three row tuples of plain floats (the controller's hot path)."""
    t2 = x * x + y * y + z * z
    if t2 < _SMALL_ANGLE * _SMALL_ANGLE:
        c = 1.0 - 0.5 * t2
        a = 1.0 - t2 / 6.0
        b = 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        h = math.sin(0.5 * t)
        c = math.cos(t)
        a = math.sin(t) / t
        b = 2.0 * h * h / t2
    bx, by, bz = b * x, b * y, b * z
    ax, ay, az = a * x, a * y, a * z
    return (
        (c + bx * x, bx * y - az, bx * z + ay),
        (by * x + az, c + by * y, by * z - ax),
        (bz * x - ay, bz * y + ax, c + bz * z),
    )


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis · angle, angle in [0, pi]) of a rotation matrix.

    Goes through the unit quaternion by Shepperd's method (largest of w², x², y², z² first;
    Shepperd, J. Guidance & Control 1(3), 1978), so it stays accurate near 0 and near pi. At
    exactly pi both ``r`` and ``-r`` are correct; the one returned has its largest component
    positive.
    """
    R = check_rotation(R, "matrix_to_rotvec")
    m00, m01, m02 = R[0, 0], R[0, 1], R[0, 2]
    m10, m11, m12 = R[1, 0], R[1, 1], R[1, 2]
    m20, m21, m22 = R[2, 0], R[2, 1], R[2, 2]
    tr = m00 + m11 + m22
    k = int(np.argmax((tr, m00, m11, m22)))
    if k == 0:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        w, qx, qy, qz = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif k == 1:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        w, qx, qy, qz = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif k == 2:
        s = 2.0 * math.sqrt(max(1.0 - m00 + m11 - m22, 0.0))
        w, qx, qy, qz = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 - m00 - m11 + m22, 0.0))
        w, qx, qy, qz = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    n = math.sqrt(w * w + qx * qx + qy * qy + qz * qz)
    w, qx, qy, qz = w / n, qx / n, qy / n, qz / n
    if w < 0.0:
        w, qx, qy, qz = -w, -qx, -qy, -qz
    v = math.sqrt(qx * qx + qy * qy + qz * qz)
    if v < 1e-300:
        return np.zeros(3)
    angle = 2.0 * math.atan2(v, w)
    if w == 0.0:  # exactly pi: pick the sign with the largest component positive
        comps = (qx, qy, qz)
        j = max(range(3), key=lambda i: abs(comps[i]))
        if comps[j] < 0:
            qx, qy, qz = -qx, -qy, -qz
    scale = angle / v
    return np.array([qx * scale, qy * scale, qz * scale])


def pose_to_matrix(pose: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """UR pose ``(x, y, z, rx, ry, rz)`` -> ``(base_R_tcp, base_p_tcp)``."""
    if len(pose) != 6:
        raise ValueError(f"pose_to_matrix: a UR pose has 6 numbers (x, y, z, rx, ry, rz), got {len(pose)}")
    return rotvec_to_matrix(pose[3:6]), np.array([float(pose[0]), float(pose[1]), float(pose[2])])


def matrix_to_pose(R: np.ndarray, p: Sequence[float] | np.ndarray) -> np.ndarray:
    """``(base_R_tcp, base_p_tcp)`` -> UR pose ``(x, y, z, rx, ry, rz)``."""
    p = np.asarray(p, dtype=float)
    if p.shape != (3,):
        raise ValueError(f"matrix_to_pose: position must have 3 components, got shape {p.shape}")
    return np.concatenate([p, matrix_to_rotvec(R)])


# --------------------------------------------------------------------------------------------
# Wrenches
# --------------------------------------------------------------------------------------------
def rotate_wrench(b_R_a: np.ndarray, wrench_a: np.ndarray) -> np.ndarray:
    """Re-express a wrench in a rotated frame (same reference point): ``[R f, R τ]``."""
    w = np.asarray(wrench_a, dtype=float)
    if w.shape != (6,):
        raise ValueError(f"rotate_wrench: a wrench has 6 components [Fx, Fy, Fz, Tx, Ty, Tz], got {w.shape}")
    # (3,3) @ (3,2): both halves in one product
    return (b_R_a @ w.reshape(2, 3).T).T.ravel()


def transport_wrench(
    b_R_a: np.ndarray, b_p_a: Sequence[float] | np.ndarray, wrench_a: np.ndarray
) -> np.ndarray:
    """A wrench measured at the origin of frame ``a``, as seen at the origin of frame ``b``.

    ``b_p_a`` is the origin of ``a`` in ``b`` (m). ``f_b = R f_a``, ``τ_b = R τ_a + b_p_a × f_b``.
    """
    w = rotate_wrench(b_R_a, wrench_a)
    px, py, pz = float(b_p_a[0]), float(b_p_a[1]), float(b_p_a[2])
    fx, fy, fz = w[0], w[1], w[2]
    w[3] += py * fz - pz * fy
    w[4] += pz * fx - px * fz
    w[5] += px * fy - py * fx
    return w


# --------------------------------------------------------------------------------------------
# Sensor mounting
# --------------------------------------------------------------------------------------------
def tcp_R_sensor_from_home(base_R_sensor_home: np.ndarray, home_base_R_tcp: np.ndarray) -> np.ndarray:
    """The fixed mounting rotation, from the sensor orientation known at the home pose.

    SPEC §3.2 gives ``base_R_sensor`` at the home pose only; a sensor rigidly mounted on the tool
    keeps ``tcp_R_sensor = home_base_R_tcpᵀ @ base_R_sensor_home``, so that at any pose
    ``base_R_sensor = base_R_tcp @ tcp_R_sensor``.
    """
    Rs = check_rotation(base_R_sensor_home, "base_R_sensor_home")
    Rt = check_rotation(home_base_R_tcp, "home_base_R_tcp")
    return Rt.T @ Rs


@dataclass(frozen=True)
class SensorMount:
    """How a sensor's frame follows the tool.

    ``mode="kinematic"``: ``base_R_sensor = base_R_tcp @ tcp_R_sensor`` (a rigid mount);
    ``mode="fixed"``: the home rotation at every pose, as the seed did (SPEC §3.2).
    """

    tcp_R_sensor: np.ndarray
    base_R_sensor_home: np.ndarray
    mode: Literal["kinematic", "fixed"] = "kinematic"

    def base_R_sensor(self, base_R_tcp: np.ndarray) -> np.ndarray:
        if self.mode == "fixed":
            return self.base_R_sensor_home
        return base_R_tcp @ self.tcp_R_sensor

    @classmethod
    def from_home(
        cls, base_R_sensor_home: np.ndarray, home_tcp_pose: Sequence[float] | np.ndarray,
        mode: Literal["kinematic", "fixed"] = "kinematic",
    ) -> SensorMount:
        if mode not in ("kinematic", "fixed"):
            raise ValueError(f"SensorMount: mode {mode!r} must be 'kinematic' or 'fixed'")
        home_R, _ = pose_to_matrix(home_tcp_pose)
        Rs = check_rotation(base_R_sensor_home, "base_R_sensor_home")
        return cls(tcp_R_sensor_from_home(Rs, home_R), Rs, mode)

    @classmethod
    def from_config(
        cls, frames: FramesParams, sensor: Literal["wrist", "probe", "loadcell"],
        home_tcp_pose: Sequence[float] | np.ndarray,
    ) -> SensorMount:
        """From ``cfg.frames`` and ``cfg.robot.home_tcp_pose``."""
        keys = {"wrist": "wrist_zyx_rad", "probe": "probe_zyx_rad", "loadcell": "loadcell_zyx_rad"}
        if sensor not in keys:
            raise ValueError(f"SensorMount.from_config: sensor {sensor!r} must be one of {sorted(keys)}")
        zyx = getattr(frames, keys[sensor])
        return cls.from_home(euler_zyx_to_matrix(*zyx), home_tcp_pose, frames.mode)
