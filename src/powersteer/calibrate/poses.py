"""Pose sets (planned on a spherical cap, checked before the robot moves) and measuring at one pose."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from powersteer.calibrate._common import CalibrationError
from powersteer.calibrate.rig import CalibrationRig
from powersteer.config import Config
from powersteer.core import gravity as grav
from powersteer.core.frames import (
    SensorMount,
    matrix_to_pose,
    pose_to_matrix,
    rot_z,
    rotvec_to_matrix,
)

__all__ = ["tilted_pose", "PosePlan", "plan_from_poses", "plan_poses", "wait_still", "PoseRecord", "record_pose"]


#: the golden angle (rad): successive azimuths never line up (Vogel's spiral)
_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


def tilted_pose(home_pose6: Sequence[float], tilt_rad: float, azimuth_rad: float, spin_rad: float,
                pivot_tcp_m: Sequence[float]) -> np.ndarray:
    """The home pose tilted by ``tilt_rad`` about the horizontal base axis at ``azimuth_rad`` (from x),
    turned by ``spin_rad`` about the tool's own z axis, rotated about the pivot (TCP frame at home)."""
    R_home, p_home = pose_to_matrix(home_pose6)
    pivot = np.asarray(pivot_tcp_m, dtype=float)
    axis = np.array([math.cos(azimuth_rad), math.sin(azimuth_rad), 0.0])
    R = rotvec_to_matrix(axis * tilt_rad) @ R_home @ rot_z(spin_rad)
    pivot_base = p_home + R_home @ pivot
    return matrix_to_pose(R, pivot_base - R @ pivot)


@dataclass(frozen=True)
class PosePlan:
    """The poses to visit (in travel order), which are held out, and the identifiability checks."""

    poses: np.ndarray              # (K, 6) TCP poses, travel order; poses[0] is home
    tilt_deg: np.ndarray           # (K,) angle of the tool axis from straight down
    azimuth_deg: np.ndarray        # (K,) direction of the tilt (base frame, from +x)
    spin_deg: np.ndarray           # (K,) turn about the tool's own axis
    base_R_sensor: np.ndarray      # (K, 3, 3) expected sensor orientations
    holdout: np.ndarray            # (K,) bool
    check_ten_param: grav.PoseSpread
    check_seed: grav.PoseSpread

    @property
    def fit_index(self) -> np.ndarray:
        return np.flatnonzero(~self.holdout)

    def describe(self) -> str:
        n_hold = int(self.holdout.sum())
        return (f"{len(self.poses)} poses ({len(self.poses) - n_hold} fitted, {n_hold} held out), tilt up to "
                f"{float(np.max(self.tilt_deg)):.1f} deg\n  ten-parameter fit: {self.check_ten_param}\n"
                f"  seed fit: {self.check_seed}")


def _tilt_azimuth(base_R_tcp: np.ndarray) -> tuple[float, float]:
    """Tilt of the tool z axis from straight down, and the azimuth of that tilt (deg)."""
    z = base_R_tcp[:, 2]
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, -float(z[2])))))
    az = math.degrees(math.atan2(float(z[1]), float(z[0]))) if math.hypot(z[0], z[1]) > 1e-9 else 0.0
    return tilt, az


def _holdout_mask(K: int, n_hold: int) -> np.ndarray:
    """Hold out ``n_hold`` poses spread evenly over the generation order, never the home pose (index 0)."""
    mask = np.zeros(K, dtype=bool)
    if n_hold <= 0:
        return mask
    idx = np.unique(np.round(np.linspace(1, K - 1, n_hold + 2)[1:-1]).astype(int))
    mask[idx] = True
    return mask


def _travel_order(poses: np.ndarray) -> np.ndarray:
    """Greedy nearest neighbour on orientation (then position) from the home pose: short, slow moves."""
    Rs = [pose_to_matrix(p)[0] for p in poses]
    left = list(range(1, len(poses)))
    order = [0]
    while left:
        R0 = Rs[order[-1]]
        d = [math.acos(max(-1.0, min(1.0, (np.trace(R0.T @ Rs[j]) - 1.0) / 2.0))) for j in left]
        order.append(left.pop(int(np.argmin(d))))
    return np.array(order)


def plan_from_poses(cfg: Config, poses: Sequence[Sequence[float]], holdout: Sequence[bool] | None = None,
                    home_index: int = 0) -> PosePlan:
    """Check a given pose list (TCP poses; ``poses[home_index]`` is the home pose where the seed model is
    zeroed) and return the plan; raises :class:`CalibrationError` with the reason when the set cannot
    identify the parameters or leaves the workspace. Nothing moves."""
    P = np.asarray(poses, dtype=float)
    if P.ndim != 2 or P.shape[1] != 6 or len(P) == 0 or not np.all(np.isfinite(P)):
        raise CalibrationError(f"poses must be a non-empty list of finite (x, y, z, rx, ry, rz), got shape {P.shape}")
    if not 0 <= home_index < len(P):
        raise CalibrationError(f"home_index {home_index} is not one of the {len(P)} poses")
    if home_index != 0:
        order = [home_index] + [i for i in range(len(P)) if i != home_index]
        P = P[order]
        if holdout is not None:
            holdout = [bool(holdout[i]) for i in order]
    K = len(P)
    hold = np.zeros(K, dtype=bool) if holdout is None else np.asarray(holdout, dtype=bool)
    if hold.shape != (K,):
        raise CalibrationError(f"holdout has {hold.shape} flags for {K} poses")
    if hold[0]:
        raise CalibrationError("the home pose cannot be held out: the seed model is zeroed there")
    mount = SensorMount.from_config(cfg.frames, "wrist", cfg.robot.home_tcp_pose)
    Rtcp = [pose_to_matrix(p)[0] for p in P]
    Rs = np.array([mount.base_R_sensor(R) for R in Rtcp])
    ta = np.array([_tilt_azimuth(R) for R in Rtcp])
    R_home_tcp = Rtcp[0]
    spin = []
    for R in Rtcp:
        # turn about the tool axis: the tool x axis against the home x axis carried by the tilt
        z0, z1 = R_home_tcp[:, 2], R[:, 2]
        ax = np.cross(z0, z1)
        s, c = float(np.linalg.norm(ax)), float(z0 @ z1)
        tilt_R = rotvec_to_matrix(ax / s * math.atan2(s, c)) if s > 1e-12 else np.eye(3)
        x_ref = tilt_R @ R_home_tcp[:, 0]
        spin.append(math.degrees(math.atan2(float(np.cross(x_ref, R[:, 0]) @ z1), float(x_ref @ R[:, 0]))))
    # workspace and tilt limits
    sc = cfg.safety
    lo, hi = np.asarray(sc.workspace_min_m), np.asarray(sc.workspace_max_m)
    for i, p in enumerate(P):
        if np.any(p[:3] < lo) or np.any(p[:3] > hi):
            raise CalibrationError(
                f"pose {i} TCP position {np.round(p[:3], 3).tolist()} m is outside the workspace "
                f"{list(lo)}..{list(hi)} m (safety.workspace_min_m/max_m); move robot.home_tcp_pose or reduce "
                "calibration.max_tilt_deg")
    max_tilt = cfg.calibration.max_tilt_deg
    if np.any(ta[:, 0] > max_tilt + 1e-6):
        i = int(np.argmax(ta[:, 0]))
        raise CalibrationError(f"pose {i} tilts the probe {ta[i, 0]:.1f} deg from straight down, beyond "
                               f"calibration.max_tilt_deg = {max_tilt} deg")
    g = cfg.gravity
    fit = ~hold
    ck_t = grav.check_pose_set(Rs[fit], "ten_param", min_poses=g.min_poses,
                               max_condition_number=g.max_condition_number).spread
    ck_s = grav.check_pose_set(Rs[fit], "seed", base_R_sensor_home=Rs[0], min_poses=g.min_poses,
                               max_condition_number=g.max_condition_number).spread
    problems = [f"{name}: {ck.problem}" for name, ck in (("ten-parameter model", ck_t), ("seed model", ck_s))
                if ck.problem]
    if problems:
        raise CalibrationError("pose set refused before moving: " + "; ".join(problems))
    return PosePlan(P, ta[:, 0], ta[:, 1], np.array(spin), Rs, hold, ck_t, ck_s)


def plan_poses(cfg: Config, n_poses: int | None = None, holdout: int | None = None,
               max_tilt_deg: float | None = None, home_pose6: Sequence[float] | None = None) -> PosePlan:
    """The default pose set: home plus ``n_poses - 1`` tilts on an equal-area spiral over the cap of
    half-angle ``max_tilt_deg`` (the last one at the full tilt), with spins about the tool axis within
    ``±calibration.spin_deg``; ``holdout`` of them held out; ordered for short moves; checked."""
    cc = cfg.calibration
    K = cc.poses if n_poses is None else int(n_poses)
    n_hold = cc.holdout if holdout is None else int(holdout)
    tmax = math.radians(cc.max_tilt_deg if max_tilt_deg is None else float(max_tilt_deg))
    if K < 2:
        raise CalibrationError(f"--poses {K}: need the home pose and at least {cfg.gravity.min_poses} more")
    if not 0 <= n_hold <= K - 1 - cfg.gravity.min_poses:
        raise CalibrationError(
            f"--holdout {n_hold}: with {K} poses at most {max(K - 1 - cfg.gravity.min_poses, 0)} can be held out "
            f"(the fit needs the home pose and {cfg.gravity.min_poses} more)")
    if not 0.0 < tmax <= math.pi / 2 + 1e-12:
        raise CalibrationError(f"max tilt {math.degrees(tmax)} deg must be in (0, 90]")
    home = cfg.robot.home_tcp_pose if home_pose6 is None else home_pose6
    spin_max = math.radians(cc.spin_deg)
    poses = [np.asarray(home, dtype=float)]
    for k in range(1, K):
        cos_t = 1.0 - (1.0 - math.cos(tmax)) * k / (K - 1)     # equal area per pose on the cap
        az = k * _GOLDEN_ANGLE
        spin = spin_max * math.sin(k * 2.0 * _GOLDEN_ANGLE)
        poses.append(tilted_pose(home, math.acos(cos_t), az, spin, cc.pivot_tcp_m))
    P = np.array(poses)
    hold = _holdout_mask(K, n_hold)
    order = _travel_order(P)
    return plan_from_poses(cfg, P[order], hold[order])


def wait_still(rig: CalibrationRig, cfg: Config, settle_s: float) -> float:
    """Wait ``settle_s``, then until the TCP is still; returns the time waited beyond the settle."""
    cc = cfg.calibration
    rig.wait(settle_s)
    extra = 0.0
    while True:
        st = rig.robot_state()
        if not st.running:
            raise CalibrationError(f"robot is not running ({st.status}); clear the stop and start again")
        v = float(np.linalg.norm(st.tcp_twist[:3]))
        w = float(np.linalg.norm(st.tcp_twist[3:]))
        if v < cc.still_linear_mps and w < cc.still_angular_rps:
            return extra
        if extra >= cc.still_timeout_s:
            raise CalibrationError(
                f"robot not still {extra:.1f} s after settling: TCP at {v * 1000:.1f} mm/s, {w:.3f} rad/s "
                f"(limits {cc.still_linear_mps * 1000:.1f} mm/s, {cc.still_angular_rps} rad/s, "
                "calibration.still_*); is something pushing the robot?")
        rig.wait(cc.still_poll_s)
        extra += cc.still_poll_s


@dataclass(frozen=True)
class PoseRecord:
    """The readings at one static pose."""

    index: int
    commanded_pose: np.ndarray      # (6,)
    tcp_pose: np.ndarray            # (6,) measured
    q: np.ndarray                   # (6,) joint angles
    base_R_sensor: np.ndarray       # (3, 3) from the measured pose
    tilt_deg: float
    azimuth_deg: float
    spin_deg: float
    mean: np.ndarray                # (6,) mean wrench, sensor frame
    std: np.ndarray                 # (6,) sample standard deviation
    count: int
    drift: np.ndarray               # (6,) mean of the second half minus the first half
    holdout: bool
    attempts: int

    @property
    def standard_error(self) -> np.ndarray:
        """(6,) standard error of the mean: the noise floor of this pose's residual."""
        return self.std / math.sqrt(self.count)


def _stillness_problem(samples: np.ndarray, cfg: Config) -> tuple[str | None, np.ndarray, np.ndarray]:
    std = samples.std(axis=0, ddof=1) if len(samples) > 1 else np.zeros(6)
    h = len(samples) // 2
    drift = samples[h:].mean(axis=0) - samples[:h].mean(axis=0) if h >= 1 else np.zeros(6)
    b, cc = cfg.bias, cfg.calibration
    names = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
    std_lim = np.array([b.max_force_std_n] * 3 + [b.max_torque_std_nm] * 3)
    # the difference of two half means has standard error 2 std / sqrt(N) for white noise
    drift_lim = np.array([cc.max_drift_force_n] * 3 + [cc.max_drift_torque_nm] * 3) + \
        cc.drift_sigmas * 2.0 * std / math.sqrt(max(len(samples), 1))
    bad = [f"{names[i]} std {std[i]:.3g} > {std_lim[i]:.3g}" for i in range(6) if std[i] > std_lim[i]]
    bad += [f"{names[i]} drift {drift[i]:+.3g} beyond ±{drift_lim[i]:.3g}" for i in range(6)
            if abs(drift[i]) > drift_lim[i]]
    return ("; ".join(bad) or None), std, drift


def _read_timeout(cfg: Config, n: int) -> float:
    cc = cfg.calibration
    return cc.read_timeout_factor * n / cfg.sensors.wrist_rate_hz + cc.read_timeout_extra_s


def record_pose(rig: CalibrationRig, cfg: Config, mount: SensorMount, index: int, pose6: np.ndarray,
                samples: int, settle_s: float, holdout: bool = False) -> PoseRecord:
    """moveL to the pose, settle, wait until still, read ``samples`` readings and check their stillness."""
    cc = cfg.calibration
    rig.move_linear(pose6, cc.speed, cc.accel)
    problem = None
    for attempt in range(1, cc.pose_retries + 2):
        wait_still(rig, cfg, settle_s)
        W = rig.read_wrench(samples, _read_timeout(cfg, samples))
        problem, std, drift = _stillness_problem(W, cfg)
        if problem is None:
            st = rig.robot_state()
            R_tcp, _ = pose_to_matrix(st.tcp_pose)
            tilt, az = _tilt_azimuth(R_tcp)
            return PoseRecord(index, np.asarray(pose6, dtype=float).copy(), np.asarray(st.tcp_pose, dtype=float),
                              np.asarray(rig.joint_positions(), dtype=float), mount.base_R_sensor(R_tcp), tilt, az,
                              0.0, W.mean(axis=0), std, len(W), drift, holdout, attempt)
    raise CalibrationError(
        f"pose {index}: the readings were not still after {cc.pose_retries + 1} tries ({problem}); keep hands "
        "and cables off the tool (limits: bias.max_*_std, calibration.max_drift_*)")

