"""Tool-weight (gravity) compensation of the wrist wrench, and its identification from static poses.

The wrist sensor reads ``w = w_hand + w_expected(pose)`` where ``w_expected`` is what it reads
with nothing touching the tool. Both models below predict ``w_expected`` from the gravity
direction in the sensor frame, ``g_s = sensor_R_base @ [0, 0, -g] = -g * base_R_sensor[2, :]``:

* :class:`SeedGravityModel` (SPEC §3.3, the report's eq. 5): weight ``W = m g``, centre of mass
  ``c`` (the seed identified c_x, c_y only), sensor zeroed at the home pose:
  ``w_expected(R) = w_grav(R) - w_grav(home)`` with ``f_grav = m g_s``, ``τ_grav = c × f_grav``.
* :class:`TenParamGravityModel` (SPEC §3.3; Kubus et al. 2008, KTH force_torque_tools, static
  case): ``θ = [m, m c_x, m c_y, m c_z, f_bias(3), τ_bias(3)]``, ``f = m g_s + f_bias``,
  ``τ = -[g_s]× (m c) + τ_bias``. It holds for a zeroed or an un-zeroed sensor: zeroing only moves
  the biases.

Both are affine in the third row of ``base_R_sensor``: ``w_expected = A @ base_R_sensor[2] + b``
with ``A`` (6x3) and ``b`` (6,) precomputed, so :meth:`compensate` is one small product.

Identification (:func:`identify_seed`, :func:`identify_ten_param`) takes, per static pose with no
hand on the tool, ``base_R_sensor`` and the mean wrench over the pose (optionally the number of
samples averaged, which weights the pose and scales the standard errors). The pose set is
checked for identifiability *before* solving (:func:`check_pose_set`); a degenerate set raises
:class:`GravityIdentificationError`.

Rebias at any pose (see ``powersteer.core.bias``): the offset to subtract from raw readings is
``mean(raw - model.expected_wrench(base_R_sensor))`` over hand-free samples; the compensated
wrench at that pose is then zero without a gravity-sized jump.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from powersteer.core.frames import check_rotation, skew
from powersteer.core.params import GravityParams

__all__ = [
    "GravityIdentificationError",
    "GravitySample",
    "GravityModel",
    "SeedGravityModel",
    "TenParamGravityModel",
    "NullGravityModel",
    "IdentificationResult",
    "PoseSpread",
    "PoseSetCheck",
    "check_pose_set",
    "identify_seed",
    "identify_ten_param",
    "identify",
    "from_config",
    "MountResult",
    "identify_mount_rotation",
]

# Defaults when no config is passed: read from the schema (GravityParams), the one source of these numbers.
_DEFAULT_MIN_POSES: int = GravityParams.model_fields["min_poses"].default
_DEFAULT_MAX_CONDITION: float = GravityParams.model_fields["max_condition_number"].default

TEN_PARAM_NAMES = ("m", "m_cx", "m_cy", "m_cz", "f_bias_x", "f_bias_y", "f_bias_z",
                   "tau_bias_x", "tau_bias_y", "tau_bias_z")
SEED_PARAM_NAMES = ("weight", "c_x", "c_y")


class GravityIdentificationError(ValueError):
    """The poses (or samples) cannot identify the gravity model; the message says what to add."""


@dataclass(frozen=True)
class GravitySample:
    """One static pose: orientation, mean wrench over the pose (sensor frame), samples averaged."""

    base_R_sensor: np.ndarray
    wrench_sensor: np.ndarray
    count: int = 1


# --------------------------------------------------------------------------------------------
# Models
# --------------------------------------------------------------------------------------------
class GravityModel:
    """``w_expected(R) = A @ R[2] + b``; subclasses set ``_A`` (6x3) and ``_b`` (6,)."""

    _A: np.ndarray
    _b: np.ndarray
    kind: str = ""

    def expected_wrench(self, base_R_sensor: np.ndarray) -> np.ndarray:
        """The reading (sensor frame) with nothing touching the tool, at this orientation."""
        return self._A @ base_R_sensor[2] + self._b

    def compensate(self, wrench_sensor: np.ndarray, base_R_sensor: np.ndarray) -> np.ndarray:
        """Hand wrench in the sensor frame: the reading minus the expected hand-free reading.

        Hot path (a few µs): ``base_R_sensor`` must be a (3, 3) float array and ``wrench_sensor``
        a (6,) array; no further validation is done here.
        """
        return wrench_sensor - (self._A @ base_R_sensor[2] + self._b)


class SeedGravityModel(GravityModel):
    """SPEC §3.3 eq. 5: ``w_hand = w_ext - w_grav(pose) + w_grav(home)`` (sensor zeroed at home).

    ``weight_n`` is ``W = m g`` (N, positive; the seed reported "-mg" = -4.7631 N), ``com_m`` the
    centre of mass in the sensor frame (the seed identified x, y; z defaults to 0).
    """

    kind = "seed"

    def __init__(self, weight_n: float, com_m: Sequence[float], base_R_sensor_home: np.ndarray,
                 g: float = 9.81) -> None:
        c = np.asarray(com_m, dtype=float).reshape(-1)
        if c.shape == (2,):
            c = np.array([c[0], c[1], 0.0])
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(
                f"SeedGravityModel: com_m must be (c_x, c_y) or (c_x, c_y, c_z) in m, got {com_m!r}")
        if not (math.isfinite(weight_n) and weight_n >= 0.0):
            raise ValueError(f"SeedGravityModel: weight_n = {weight_n!r} must be a finite weight m·g >= 0 N")
        if not (math.isfinite(g) and g > 0.0):
            raise ValueError(f"SeedGravityModel: g = {g!r} must be > 0 m/s²")
        self.weight_n = float(weight_n)
        self.com_m = c
        self.g = float(g)
        self.base_R_sensor_home = check_rotation(base_R_sensor_home, "base_R_sensor_home")
        # w_grav(R) = A @ R[2] with f = W u, u = -R[2]; τ = c × f
        self._A = -self.weight_n * np.vstack([np.eye(3), skew(c)])
        self._b = -(self._A @ self.base_R_sensor_home[2])

    @property
    def mass_kg(self) -> float:
        return self.weight_n / self.g

    def gravity_wrench(self, base_R_sensor: np.ndarray) -> np.ndarray:
        """``w_grav(R)``: the tool's own load at this orientation (not zeroed)."""
        return self._A @ base_R_sensor[2]

    def __repr__(self) -> str:
        return f"SeedGravityModel(weight_n={self.weight_n!r}, com_m={self.com_m.tolist()!r}, g={self.g!r})"


class TenParamGravityModel(GravityModel):
    """``f = m g_s + f_bias``, ``τ = -[g_s]× (m c) + τ_bias`` (SPEC §3.3)."""

    kind = "ten_param"

    def __init__(self, mass_kg: float, com_m: Sequence[float], force_bias_n: Sequence[float] = (0, 0, 0),
                 torque_bias_nm: Sequence[float] = (0, 0, 0), g: float = 9.81) -> None:
        vecs = {}
        for name, v in (("com_m", com_m), ("force_bias_n", force_bias_n), ("torque_bias_nm", torque_bias_nm)):
            a = np.asarray(v, dtype=float).reshape(-1)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ValueError(f"TenParamGravityModel: {name} must be 3 finite numbers, got {v!r}")
            vecs[name] = a
        if not math.isfinite(mass_kg):
            raise ValueError(f"TenParamGravityModel: mass_kg = {mass_kg!r} is not finite")
        if not (math.isfinite(g) and g > 0.0):
            raise ValueError(f"TenParamGravityModel: g = {g!r} must be > 0 m/s²")
        self.mass_kg = float(mass_kg)
        self.com_m = vecs["com_m"]
        self.force_bias_n = vecs["force_bias_n"]
        self.torque_bias_nm = vecs["torque_bias_nm"]
        self.g = float(g)
        self._A = -self.g * self.mass_kg * np.vstack([np.eye(3), skew(self.com_m)])
        self._b = np.concatenate([self.force_bias_n, self.torque_bias_nm])

    @property
    def theta(self) -> np.ndarray:
        """``[m, m c_x, m c_y, m c_z, f_bias(3), τ_bias(3)]``."""
        m = self.mass_kg
        return np.concatenate([[m], m * self.com_m, self.force_bias_n, self.torque_bias_nm])

    def __repr__(self) -> str:
        return (f"TenParamGravityModel(mass_kg={self.mass_kg!r}, com_m={self.com_m.tolist()!r}, "
                f"force_bias_n={self.force_bias_n.tolist()!r}, "
                f"torque_bias_nm={self.torque_bias_nm.tolist()!r}, g={self.g!r})")


class NullGravityModel(GravityModel):
    """No compensation (``gravity.model = "none"``): the hand wrench is the reading."""

    kind = "none"

    def __init__(self) -> None:
        self._A = np.zeros((6, 3))
        self._b = np.zeros(6)

    def compensate(self, wrench_sensor: np.ndarray, base_R_sensor: np.ndarray) -> np.ndarray:
        return np.array(wrench_sensor, dtype=float)


def from_config(cfg: GravityParams, base_R_sensor_home: np.ndarray) -> GravityModel:
    """The model named by ``cfg.model`` with the configured parameters.

    ``ten_param`` with ``zeroed_at_home``: the configured biases are those *beyond* the home
    zeroing, so ``-w_grav(home)`` is added to them (the model then reads zero at home, as the
    zeroed sensor does; with zero configured biases it equals the seed model).
    """
    if cfg.model == "none":
        return NullGravityModel()
    if cfg.model == "seed":
        return SeedGravityModel(cfg.mass_kg * cfg.g_mps2, cfg.com_m, base_R_sensor_home, cfg.g_mps2)
    if cfg.model == "ten_param":
        fb = np.asarray(cfg.force_bias_n, dtype=float)
        tb = np.asarray(cfg.torque_bias_nm, dtype=float)
        if cfg.zeroed_at_home:
            R_home = check_rotation(base_R_sensor_home, "base_R_sensor_home")
            w_home = TenParamGravityModel(cfg.mass_kg, cfg.com_m, g=cfg.g_mps2).expected_wrench(R_home)
            fb = fb - w_home[:3]
            tb = tb - w_home[3:]
        return TenParamGravityModel(cfg.mass_kg, cfg.com_m, fb, tb, cfg.g_mps2)
    raise ValueError(f"gravity.model = {cfg.model!r}: expected 'seed', 'ten_param' or 'none'")


# --------------------------------------------------------------------------------------------
# Pose-set checks
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PoseSpread:
    """How the gravity directions of a pose set cover the sphere."""

    n_poses: int
    #: singular values of the centred unit gravity directions (K x 3): how far they spread, per axis
    spread_singular_values: tuple[float, float, float]
    #: largest angle between any pose's gravity direction and the mean direction (deg)
    max_tilt_deg: float
    #: singular values of the (scaled) design matrix; min/max gives the condition number
    design_singular_values: tuple[float, ...]
    condition_number: float
    #: None if the set identifies the model; otherwise what is wrong and what to add
    problem: str | None = None

    @property
    def ok(self) -> bool:
        return self.problem is None

    def __str__(self) -> str:
        sv = ", ".join(f"{s:.3g}" for s in self.spread_singular_values)
        text = (f"{self.n_poses} poses, gravity-direction spread singular values ({sv}), "
                f"max tilt from the mean direction {self.max_tilt_deg:.1f} deg, "
                f"condition number {self.condition_number:.3g}")
        return text + (f": {self.problem}" if self.problem else ": ok")


class PoseSetCheck(NamedTuple):
    condition_number: float
    spread: PoseSpread


def _unit_down(base_R_sensor: np.ndarray) -> np.ndarray:
    """The unit gravity direction in the sensor frame, ``sensor_R_base @ [0, 0, -1]``."""
    return -base_R_sensor[2, :]


def _ten_param_blocks(U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Design blocks for unit gravity directions U (K x 3): force [u, I3], torque [-[u]x, I3]."""
    K = U.shape[0]
    I = np.tile(np.eye(3), (K, 1))
    Hf = np.hstack([U.reshape(K * 3, 1), I])
    Ht = np.hstack([np.vstack([-skew(u) for u in U]), I])
    return Hf, Ht


def _seed_blocks(D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Seed design for direction changes D = u - u_home (K x 3), unit weight.

    Force: ``f = W d``. Torque: ``τ = c × (W d)`` with unknowns ``W c_x, W c_y`` (c_z = 0):
    ``τ = [[0, d_z], [-d_z, 0], [d_y, -d_x]] @ (c_x, c_y) W``.
    """
    K = D.shape[0]
    Hf = D.reshape(K * 3, 1)
    Ht = np.zeros((K * 3, 2))
    Ht[0::3, 1] = D[:, 2]
    Ht[1::3, 0] = -D[:, 2]
    Ht[2::3, 0] = D[:, 1]
    Ht[2::3, 1] = -D[:, 0]
    return Hf, Ht


def check_pose_set(
    rotations: Iterable[np.ndarray],
    model: Literal["ten_param", "seed"] = "ten_param",
    base_R_sensor_home: np.ndarray | None = None,
    min_poses: int = _DEFAULT_MIN_POSES,
    max_condition_number: float = _DEFAULT_MAX_CONDITION,
) -> PoseSetCheck:
    """Can these orientations (``base_R_sensor`` per pose) identify the model? Nothing is solved.

    The condition number is that of the design matrix built from *unit* gravity directions (and
    unit weight), so it does not depend on the tool: 1 is ideal (ten-parameter model: directions
    spread evenly over the sphere), large means noise is amplified that many times. For the seed
    model (no bias columns) the largest singular value is taken as at least sqrt(K), the value
    for a unit direction change per pose, so small tilts from home count as ill-conditioned. Returns
    ``(condition_number, spread)``; ``spread.problem`` says what is wrong (None when fine). Use it
    to refuse a pose set before moving the robot; :func:`identify` raises on the same problems.
    """
    Rs = [check_rotation(R, f"pose {i} base_R_sensor") for i, R in enumerate(rotations)]
    K = len(Rs)
    if K == 0:
        spread = PoseSpread(0, (0.0, 0.0, 0.0), 0.0, (), math.inf,
                            "no poses; give at least 3 static poses with different tool orientations")
        return PoseSetCheck(math.inf, spread)
    U = np.array([_unit_down(R) for R in Rs])
    mean_dir = U.mean(axis=0)
    nrm = np.linalg.norm(mean_dir)
    if nrm > 1e-12:
        cosang = np.clip(U @ (mean_dir / nrm), -1.0, 1.0)
        max_tilt = float(np.degrees(np.max(np.arccos(cosang))))
    else:
        max_tilt = 180.0
    ssv = np.linalg.svd(U - mean_dir, compute_uv=False)
    ssv = tuple(float(s) for s in np.pad(ssv, (0, 3 - len(ssv))))

    if model == "ten_param":
        Hf, Ht = _ten_param_blocks(U)
    elif model == "seed":
        if base_R_sensor_home is None:
            raise ValueError(
                "check_pose_set: the seed model needs base_R_sensor_home (the pose it was zeroed at)")
        Rh = check_rotation(base_R_sensor_home, "base_R_sensor_home")
        Hf, Ht = _seed_blocks(U - _unit_down(Rh))
    else:
        raise ValueError(f"check_pose_set: model {model!r} must be 'ten_param' or 'seed'")
    dsv = np.concatenate([np.linalg.svd(Hf, compute_uv=False), np.linalg.svd(Ht, compute_uv=False)])
    smax, smin = float(dsv.max()), float(dsv.min())
    if model == "seed":
        # the seed design scales with the direction change |u - u_home| (no unit bias columns): compare
        # with a unit change per pose, so that small tilts (a weak signal) count as ill-conditioned
        smax = max(smax, math.sqrt(K))
    # numerical rank tolerance (as numpy.linalg.matrix_rank): sv_max * max(dim) * eps
    tol = max(smax, 1.0) * Hf.shape[0] * np.finfo(float).eps
    cond = math.inf if smin <= tol else smax / smin

    sv_text = ", ".join(f"{s:.3g}" for s in ssv)
    problem = None
    if K < min_poses:
        problem = (f"only {K} pose{'s' if K != 1 else ''}; the gravity identification needs at least "
                   f"{min_poses} static poses with different tool orientations")
    elif not math.isfinite(cond) or cond > max_condition_number:
        n_distinct = 1 if ssv[0] <= 1e-9 else (2 if ssv[1] <= 1e-9 else 3)
        if model == "seed" and np.max(np.abs(Hf)) <= 1e-9:
            problem = (f"the {K} poses all have the gravity direction of the home pose (where the sensor was "
                       f"zeroed), so the weight is invisible; tilt the tool away from home about two axes")
        elif n_distinct == 1:
            problem = (f"the {K} poses span only one gravity direction (spread singular values {sv_text}); "
                       "add poses tilted about at least two different axes")
        elif n_distinct == 2 and model == "ten_param":
            problem = (f"the {K} poses span only two gravity directions (spread singular values {sv_text}); "
                       "the centre of mass along their difference is unknown; add poses tilted about a "
                       "second axis")
        elif not math.isfinite(cond):
            problem = (f"the {K} poses cannot separate the parameters (design rank-deficient, spread "
                       f"singular values {sv_text}); add poses tilted about at least two different axes")
        else:
            problem = (f"condition number {cond:.3g} exceeds the limit {max_condition_number:.3g} "
                       f"(max tilt {max_tilt:.1f} deg, spread singular values {sv_text}); tilt the tool "
                       "further, about at least two different axes")
    spread = PoseSpread(K, ssv, max_tilt, tuple(float(s) for s in dsv), cond, problem)
    return PoseSetCheck(cond, spread)


# --------------------------------------------------------------------------------------------
# Identification
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class IdentificationResult:
    """A gravity identification: parameters, their standard errors and how well the model fits."""

    model: Literal["seed", "ten_param"]
    parameter_names: tuple[str, ...]
    parameters: np.ndarray            # θ in the order of parameter_names
    standard_errors: np.ndarray       # 1-sigma, from the residual covariance
    covariance: np.ndarray            # of θ
    mass_kg: float
    mass_se_kg: float
    com_m: np.ndarray                 # (3,) sensor frame (seed: c_z fixed at 0)
    com_se_m: np.ndarray              # (3,) first-order propagation of θ's covariance
    force_bias_n: np.ndarray          # (3,) ten_param; zeros for seed
    torque_bias_nm: np.ndarray        # (3,)
    residuals: np.ndarray             # (K, 6) measured - predicted, per pose, sensor frame
    rms_force_n: float                # rms over poses and axes of the force residual
    rms_torque_nm: float
    sigma_force_n: float              # per-sample noise estimated from the residuals
    sigma_torque_nm: float
    condition_number: float
    spread: PoseSpread
    g: float
    base_R_sensor_home: np.ndarray | None = field(default=None, repr=False)

    @property
    def residual_norms(self) -> np.ndarray:
        """(K, 2): |force residual| (N), |torque residual| (N·m) per pose."""
        return np.column_stack([np.linalg.norm(self.residuals[:, :3], axis=1),
                                np.linalg.norm(self.residuals[:, 3:], axis=1)])

    def to_model(self) -> GravityModel:
        if self.model == "seed":
            assert self.base_R_sensor_home is not None
            return SeedGravityModel(self.mass_kg * self.g, self.com_m, self.base_R_sensor_home, self.g)
        return TenParamGravityModel(self.mass_kg, self.com_m, self.force_bias_n, self.torque_bias_nm, self.g)

    def config_values(self, zeroed_at_home: bool, base_R_sensor_home: np.ndarray | None = None) -> dict:
        """``gravity.*`` values that make :func:`from_config` rebuild this model.

        With ``zeroed_at_home`` (ten_param) the stored biases are those beyond the home zeroing:
        ``w_grav(home)`` is added back (the inverse of what :func:`from_config` does).
        """
        fb, tb = self.force_bias_n.copy(), self.torque_bias_nm.copy()
        if self.model == "ten_param" and zeroed_at_home:
            if base_R_sensor_home is None:
                raise ValueError("config_values: zeroed_at_home needs base_R_sensor_home")
            w = TenParamGravityModel(self.mass_kg, self.com_m, g=self.g).expected_wrench(
                check_rotation(base_R_sensor_home, "base_R_sensor_home"))
            fb, tb = fb + w[:3], tb + w[3:]
        return {
            "model": self.model,
            "mass_kg": float(self.mass_kg),
            "com_m": tuple(float(v) for v in self.com_m),
            "force_bias_n": tuple(float(v) for v in fb),
            "torque_bias_nm": tuple(float(v) for v in tb),
            "zeroed_at_home": bool(zeroed_at_home) if self.model == "ten_param" else True,
        }


def _parse_samples(
    samples: Iterable, counts: Sequence[int] | None
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    Rs, W, N = [], [], []
    for i, s in enumerate(samples):
        if isinstance(s, GravitySample):
            R, w, n = s.base_R_sensor, s.wrench_sensor, s.count
        else:
            try:
                parts = tuple(s)
            except TypeError:
                raise ValueError(f"sample {i}: expected (base_R_sensor, wrench_sensor[, count]) or a "
                                 f"GravitySample, got {type(s).__name__}") from None
            if len(parts) not in (2, 3):
                raise ValueError(f"sample {i}: expected (base_R_sensor, wrench_sensor[, count]), got "
                                 f"{len(parts)} items")
            R, w = parts[0], parts[1]
            n = parts[2] if len(parts) == 3 else 1
        Rs.append(check_rotation(R, f"sample {i} base_R_sensor"))
        w = np.asarray(w, dtype=float).reshape(-1)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise ValueError(
                f"sample {i}: wrench_sensor must be 6 finite numbers [Fx, Fy, Fz, Tx, Ty, Tz], got {w}")
        W.append(w)
        N.append(n)
    if counts is not None:
        counts = list(counts)
        if len(counts) != len(Rs):
            raise ValueError(f"counts: {len(counts)} given for {len(Rs)} samples; give one count per pose")
        N = counts
    N_arr = np.asarray(N, dtype=float)
    if np.any(~np.isfinite(N_arr)) or np.any(N_arr < 1) or np.any(N_arr != np.round(N_arr)):
        raise ValueError(f"counts must be whole numbers >= 1 (samples averaged per pose), got {list(N)}")
    return Rs, (np.array(W) if W else np.zeros((0, 6))), N_arr


def _wls(H: np.ndarray, z: np.ndarray, wts: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Weighted least squares; returns θ, cov(θ), per-unit-weight variance σ², residual z - Hθ.

    Row weights are sample counts: a pose mean over n samples has variance σ²/n.
    """
    sw = np.sqrt(wts)
    Hw = H * sw[:, None]
    zw = z * sw
    theta, *_ = np.linalg.lstsq(Hw, zw, rcond=None)
    r = z - H @ theta
    dof = H.shape[0] - H.shape[1]
    sigma2 = float(np.sum(wts * r * r) / dof) if dof > 0 else math.nan
    cov = sigma2 * np.linalg.inv(Hw.T @ Hw)
    return theta, cov, sigma2, r


def identify_ten_param(
    samples: Iterable,
    g: float = 9.81,
    counts: Sequence[int] | None = None,
    min_poses: int = _DEFAULT_MIN_POSES,
    max_condition_number: float = _DEFAULT_MAX_CONDITION,
) -> IdentificationResult:
    """Least squares for ``θ = [m, m c, f_bias, τ_bias]`` from K static poses (zeroed or not).

    Forces depend only on ``(m, f_bias)`` and torques only on ``(m c, τ_bias)``, so the 6K x 10
    system is block diagonal and is solved as its two blocks; each block gets its own noise
    variance (N and N·m differ), estimated from its residuals.
    """
    Rs, W, N = _parse_samples(samples, counts)
    check = check_pose_set(Rs, "ten_param", min_poses=min_poses, max_condition_number=max_condition_number)
    if check.spread.problem:
        raise GravityIdentificationError(check.spread.problem)
    K = len(Rs)
    U = np.array([_unit_down(R) for R in Rs])
    Hf, Ht = _ten_param_blocks(g * U)  # g_s = g u
    wts = np.repeat(N, 3)
    th_f, cov_f, s2f, rf = _wls(Hf, W[:, :3].reshape(-1), wts)
    th_t, cov_t, s2t, rt = _wls(Ht, W[:, 3:].reshape(-1), wts)
    theta = np.concatenate([th_f[:1], th_t[:3], th_f[1:], th_t[3:]])
    cov = np.zeros((10, 10))
    idx_f, idx_t = [0, 4, 5, 6], [1, 2, 3, 7, 8, 9]
    cov[np.ix_(idx_f, idx_f)] = cov_f
    cov[np.ix_(idx_t, idx_t)] = cov_t
    se = np.sqrt(np.diag(cov))
    m = float(theta[0])
    if abs(m) < 1e-12:
        raise GravityIdentificationError(
            f"identified mass {m:.3g} kg is zero: the centre of mass is undefined; is a tool mounted?")
    mc = theta[1:4]
    com = mc / m
    # c = mc / m; m (force block) and mc (torque block) are independent
    com_se = np.sqrt(np.diag(cov_t)[:3] / m**2 + (mc / m**2) ** 2 * cov_f[0, 0])
    resid = np.column_stack([rf.reshape(K, 3), rt.reshape(K, 3)])
    return IdentificationResult(
        model="ten_param", parameter_names=TEN_PARAM_NAMES, parameters=theta, standard_errors=se,
        covariance=cov, mass_kg=m, mass_se_kg=float(se[0]), com_m=com, com_se_m=com_se,
        force_bias_n=theta[4:7].copy(), torque_bias_nm=theta[7:10].copy(), residuals=resid,
        rms_force_n=float(np.sqrt(np.mean(rf**2))), rms_torque_nm=float(np.sqrt(np.mean(rt**2))),
        sigma_force_n=math.sqrt(s2f), sigma_torque_nm=math.sqrt(s2t),
        condition_number=check.condition_number, spread=check.spread, g=float(g),
    )


def identify_seed(
    samples: Iterable,
    base_R_sensor_home: np.ndarray,
    g: float = 9.81,
    counts: Sequence[int] | None = None,
    min_poses: int = _DEFAULT_MIN_POSES,
    max_condition_number: float = _DEFAULT_MAX_CONDITION,
) -> IdentificationResult:
    """The seed's two-step fit (SPEC §3.3) on readings zeroed at the home pose.

    Step 1: ``f_i = W (u_i - u_home)`` gives the weight W by least squares. Step 2: with W fixed,
    ``τ_i = c × f_i`` with ``c = (c_x, c_y, 0)`` gives c_x, c_y. The standard error of c treats W
    as known (its relative error is far below c's).
    """
    Rh = check_rotation(base_R_sensor_home, "base_R_sensor_home")
    Rs, W, N = _parse_samples(samples, counts)
    check = check_pose_set(Rs, "seed", base_R_sensor_home=Rh, min_poses=min_poses,
                           max_condition_number=max_condition_number)
    if check.spread.problem:
        raise GravityIdentificationError(check.spread.problem)
    K = len(Rs)
    D = np.array([_unit_down(R) for R in Rs]) - _unit_down(Rh)
    Hf, Ht = _seed_blocks(D)
    wts = np.repeat(N, 3)
    th_w, cov_w, s2f, rf = _wls(Hf, W[:, :3].reshape(-1), wts)
    weight = float(th_w[0])
    if abs(weight) < 1e-12:
        raise GravityIdentificationError(f"identified weight {weight:.3g} N is zero; is a tool mounted?")
    th_c, cov_c, s2t, rt = _wls(weight * Ht, W[:, 3:].reshape(-1), wts)
    theta = np.array([weight, th_c[0], th_c[1]])
    cov = np.zeros((3, 3))
    cov[0, 0] = cov_w[0, 0]
    cov[1:, 1:] = cov_c
    se = np.sqrt(np.diag(cov))
    resid = np.column_stack([rf.reshape(K, 3), rt.reshape(K, 3)])
    return IdentificationResult(
        model="seed", parameter_names=SEED_PARAM_NAMES, parameters=theta, standard_errors=se, covariance=cov,
        mass_kg=weight / g, mass_se_kg=float(se[0]) / g, com_m=np.array([th_c[0], th_c[1], 0.0]),
        com_se_m=np.array([se[1], se[2], 0.0]), force_bias_n=np.zeros(3), torque_bias_nm=np.zeros(3),
        residuals=resid, rms_force_n=float(np.sqrt(np.mean(rf**2))),
        rms_torque_nm=float(np.sqrt(np.mean(rt**2))),
        sigma_force_n=math.sqrt(s2f), sigma_torque_nm=math.sqrt(s2t),
        condition_number=check.condition_number, spread=check.spread, g=float(g), base_R_sensor_home=Rh,
    )


def identify(samples: Iterable, cfg: GravityParams, base_R_sensor_home: np.ndarray | None = None,
             counts: Sequence[int] | None = None) -> IdentificationResult:
    """Identify the model named by ``cfg.model`` with the configured g and pose-set limits."""
    kw = dict(g=cfg.g_mps2, counts=counts, min_poses=cfg.min_poses,
              max_condition_number=cfg.max_condition_number)
    if cfg.model == "ten_param":
        return identify_ten_param(samples, **kw)
    if cfg.model == "seed":
        if base_R_sensor_home is None:
            raise ValueError(
                "identify: the seed model needs base_R_sensor_home (the pose the sensor was zeroed at)")
        return identify_seed(samples, base_R_sensor_home, **kw)
    raise ValueError(f"identify: gravity.model = {cfg.model!r} has nothing to identify; "
                     "set gravity.model to 'ten_param' or 'seed'")


# --------------------------------------------------------------------------------------------
# The sensor's mounting rotation (an extension; Bagge Carlson 2019, literature.md §6.1)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MountResult:
    """The wrist sensor's rotation on the tool, identified from the forces of static poses."""

    tcp_R_sensor: np.ndarray   # (3, 3) base_R_sensor = base_R_tcp @ tcp_R_sensor
    mass_kg: float
    force_bias_n: np.ndarray   # (3,)
    rms_force_n: float         # force residual with the identified rotation, mass and bias
    condition_number: float    # of the (unit-gravity) design [u_tcp, 1]
    scale_spread: float        # (max - min) / mean of the singular values of m g sensor_R_tcp: ~0 if rigid

    def angle_to_deg(self, tcp_R_sensor: np.ndarray) -> float:
        """Angle (deg) between this rotation and another ``tcp_R_sensor`` (e.g. the configured one)."""
        E = self.tcp_R_sensor.T @ check_rotation(tcp_R_sensor, "tcp_R_sensor")
        return math.degrees(math.acos(max(-1.0, min(1.0, (float(np.trace(E)) - 1.0) / 2.0))))


def identify_mount_rotation(base_R_tcp: Sequence[np.ndarray], force_sensor: Sequence[np.ndarray],
                            g: float = 9.81, counts: Sequence[int] | None = None,
                            max_condition_number: float = _DEFAULT_MAX_CONDITION) -> MountResult:
    """``tcp_R_sensor``, the mass and the force bias from static poses, without assuming the mount.

    Per pose ``f = m g sensor_R_tcp u + f_bias`` with ``u = tcp_R_base @ [0, 0, -1]`` (the gravity
    direction in the TCP frame, from kinematics). That is linear in ``M = m g sensor_R_tcp`` (9) and
    ``f_bias`` (3); ``M`` is then projected onto the nearest scaled rotation (orthogonal Procrustes: with
    ``M = U S Vᵀ``, ``sensor_R_tcp = U diag(1, 1, det(U Vᵀ)) Vᵀ``, ``m g = trace(S')/3``) and the bias
    refitted. Needs gravity directions that are not coplanar (tilts about two axes, of some size):
    the design ``[uᵀ, 1]`` must have rank 4.
    """
    Rt = [check_rotation(R, f"pose {i} base_R_tcp") for i, R in enumerate(base_R_tcp)]
    F = np.asarray(force_sensor, dtype=float)
    K = len(Rt)
    if F.shape != (K, 3) or not np.all(np.isfinite(F)):
        raise ValueError(f"identify_mount_rotation: need one finite force (3,) per pose, got shape {F.shape} "
                         f"for {K} poses")
    w = np.ones(K) if counts is None else np.asarray(counts, dtype=float)
    if w.shape != (K,) or np.any(w < 1):
        raise ValueError("identify_mount_rotation: counts must be one whole number >= 1 per pose")
    U = np.array([-R[2, :] for R in Rt])  # tcp_R_base @ [0, 0, -1] = -(row 2 of base_R_tcp)
    D = np.hstack([U, np.ones((K, 1))])
    sv = np.linalg.svd(D, compute_uv=False)
    cond = math.inf if K < 4 or sv[-1] <= sv[0] * 1e-12 else float(sv[0] / sv[-1])
    if not cond <= max_condition_number:
        raise GravityIdentificationError(
            f"the {K} poses cannot identify the sensor's mounting rotation (condition number {cond:.3g} > "
            f"{max_condition_number:.3g}): their gravity directions are (nearly) coplanar; tilt about two axes, "
            "further")
    sw = np.sqrt(w)[:, None]
    X, *_ = np.linalg.lstsq(D * sw, F * sw, rcond=None)  # rows: M^T (3), f_bias (1)
    M = X[:3].T
    Um, S, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(Um @ Vt))
    sensor_R_tcp = Um @ np.diag([1.0, 1.0, d]) @ Vt
    weight = float((S[0] + S[1] + d * S[2]) / 3.0)
    pred = weight * U @ sensor_R_tcp.T
    fb = np.sum(w[:, None] * (F - pred), axis=0) / np.sum(w)
    r = F - pred - fb
    return MountResult(sensor_R_tcp.T, weight / g, fb, float(np.sqrt(np.mean(r**2))), cond,
                       float((S.max() - S.min()) / S.mean()))
