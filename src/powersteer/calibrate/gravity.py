"""The gravity workflow (SPEC §3.3): move through the pose set, record, fit both models, judge the residuals."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from powersteer.calibrate._common import CalibrationError, _now
from powersteer.calibrate.poses import PosePlan, PoseRecord, plan_poses, record_pose, wait_still
from powersteer.calibrate.rig import CalibrationRig
from powersteer.config import Config
from powersteer.core import gravity as grav
from powersteer.core.frames import (
    SensorMount,
    matrix_to_euler_zyx,
    pose_to_matrix,
)

__all__ = ["GravityCalibration", "run_gravity_calibration"]


@dataclass
class GravityCalibration:
    """Everything a gravity calibration found."""

    plan: PosePlan
    records: list[PoseRecord]
    ten_param: grav.IdentificationResult
    seed: grav.IdentificationResult
    zeroed_at_home: bool
    samples_per_pose: int
    settle_s: float
    robot_name: str
    sensor_name: str
    date: str
    g: float
    wall_s: float = 0.0
    #: per pose (K, 6): reading after the home rebias (what the controller sees uncompensated)
    before: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    #: per pose (K, 6): measured minus the ten-parameter model
    after: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    #: per pose (K, 6): zeroed reading minus the seed model
    after_seed: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    #: per pose (K, 6): standard error of the pose mean (the noise floor)
    noise_floor: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    findings: list[str] = field(default_factory=list)
    unexplained: dict = field(default_factory=dict)
    #: the identified mounting rotation (``calibration.identify_mount``), or None
    mount: dict | None = None

    @property
    def holdout(self) -> np.ndarray:
        return np.array([r.holdout for r in self.records], dtype=bool)

    @property
    def base_R_sensor_home(self) -> np.ndarray:
        return self.records[0].base_R_sensor

    def _rms(self, res: np.ndarray, sl: slice, mask: np.ndarray) -> float:
        r = res[mask][:, sl]
        return float(np.sqrt(np.mean(r**2))) if r.size else math.nan

    @property
    def holdout_rms_force_n(self) -> float:
        return self._rms(self.after, slice(0, 3), self.holdout)

    @property
    def holdout_rms_torque_nm(self) -> float:
        return self._rms(self.after, slice(3, 6), self.holdout)

    @property
    def seed_holdout_rms_force_n(self) -> float:
        return self._rms(self.after_seed, slice(0, 3), self.holdout)

    @property
    def seed_holdout_rms_torque_nm(self) -> float:
        return self._rms(self.after_seed, slice(3, 6), self.holdout)

    def gravity_config_values(self, model: str = "ten_param") -> dict:
        """``gravity.*`` values for this calibration's ``model`` ('ten_param' or 'seed')."""
        res = self.ten_param if model == "ten_param" else self.seed
        return res.config_values(self.zeroed_at_home, self.base_R_sensor_home)

    def summary(self) -> dict:
        """The figures a person (or ``--json``) needs: parameters, errors, fit quality."""
        t, s = self.ten_param, self.seed
        return {
            "mass_kg": t.mass_kg, "mass_se_kg": t.mass_se_kg,
            "com_m": t.com_m.tolist(), "com_se_m": t.com_se_m.tolist(),
            "force_bias_n": t.force_bias_n.tolist(), "force_bias_se_n": t.standard_errors[4:7].tolist(),
            "torque_bias_nm": t.torque_bias_nm.tolist(), "torque_bias_se_nm": t.standard_errors[7:10].tolist(),
            "condition_number": t.condition_number,
            "fit_rms_force_n": t.rms_force_n, "fit_rms_torque_nm": t.rms_torque_nm,
            "holdout_rms_force_n": self.holdout_rms_force_n, "holdout_rms_torque_nm": self.holdout_rms_torque_nm,
            "weight_n": float(s.parameters[0]), "weight_se_n": float(s.standard_errors[0]),
            "com_xy_m": s.com_m[:2].tolist(), "com_xy_se_m": s.com_se_m[:2].tolist(),
            "seed_condition_number": s.condition_number,
            "seed_holdout_rms_force_n": self.seed_holdout_rms_force_n,
            "seed_holdout_rms_torque_nm": self.seed_holdout_rms_torque_nm,
            "poses": len(self.records), "holdout": int(self.holdout.sum()),
            "samples_per_pose": self.samples_per_pose, "zeroed_at_home": self.zeroed_at_home,
            "max_tilt_deg": float(np.max(self.plan.tilt_deg)),
            "unexplained": self.unexplained, "findings": list(self.findings),
            "robot": self.robot_name, "sensor": self.sensor_name, "date": self.date,
            "wall_seconds": self.wall_s, "mount": self.mount,
        }

    def table(self) -> str:
        """The parameters ± one standard error, as a printable table."""
        t, s = self.ten_param, self.seed
        rows = [("ten-parameter model", "", "")]
        rows.append(("  mass", f"{t.mass_kg:.5f} ± {t.mass_se_kg:.5f}", "kg"))
        for i, ax in enumerate("xyz"):
            rows.append((f"  c_{ax}", f"{t.com_m[i] * 1000:+.3f} ± {t.com_se_m[i] * 1000:.3f}", "mm"))
        for i, ax in enumerate("xyz"):
            rows.append((f"  force bias {ax}", f"{t.force_bias_n[i]:+.4f} ± {t.standard_errors[4 + i]:.4f}", "N"))
        for i, ax in enumerate("xyz"):
            rows.append((f"  torque bias {ax}",
                         f"{t.torque_bias_nm[i]:+.5f} ± {t.standard_errors[7 + i]:.5f}", "N·m"))
        rows.append(("  condition number", f"{t.condition_number:.3g}", ""))
        rows.append(("  fit RMS force / torque", f"{t.rms_force_n:.4f} / {t.rms_torque_nm:.5f}", "N / N·m"))
        rows.append(("  held-out RMS force / torque",
                     f"{self.holdout_rms_force_n:.4f} / {self.holdout_rms_torque_nm:.5f}", "N / N·m"))
        rows.append(("seed model (zeroed at home)", "", ""))
        rows.append(("  weight m·g", f"{s.parameters[0]:.4f} ± {s.standard_errors[0]:.4f}", "N"))
        rows.append(("  c_x", f"{s.com_m[0] * 1000:+.3f} ± {s.com_se_m[0] * 1000:.3f}", "mm"))
        rows.append(("  c_y", f"{s.com_m[1] * 1000:+.3f} ± {s.com_se_m[1] * 1000:.3f}", "mm"))
        rows.append(("  condition number", f"{s.condition_number:.3g}", ""))
        rows.append(("  held-out RMS force / torque",
                     f"{self.seed_holdout_rms_force_n:.4f} / {self.seed_holdout_rms_torque_nm:.5f}", "N / N·m"))
        w0 = max(len(r[0]) for r in rows)
        w1 = max(len(r[1]) for r in rows)
        return "\n".join(f"{a:<{w0}}  {b:>{w1}}  {c}".rstrip() for a, b, c in rows)


def _analyse(cal: GravityCalibration, cfg: Config) -> None:
    """Residuals before/after, noise floor, and what the model cannot explain."""
    recs = cal.records
    M = np.array([r.mean for r in recs])
    home = M[0]
    cal.before = M - home
    ten, seed = cal.ten_param.to_model(), cal.seed.to_model()
    cal.after = np.array([r.mean - ten.expected_wrench(r.base_R_sensor) for r in recs])
    cal.after_seed = np.array([(r.mean - home) - seed.expected_wrench(r.base_R_sensor) for r in recs])
    cc = cfg.calibration
    # the noise floor of a pose mean: the standard error of the samples plus the sensor's rounding (which
    # averaging does not remove when the noise is far below one step)
    res = np.array([cc.force_resolution_n] * 3 + [cc.torque_resolution_nm] * 3)
    cal.noise_floor = np.array([np.sqrt(r.standard_error**2 + res**2 / 12.0) for r in recs])
    ratio_lim = cc.unexplained_ratio
    findings, unexplained = [], {}
    for name, sl, unit in (("force", slice(0, 3), "N"), ("torque", slice(3, 6), "N·m")):
        rms = float(np.sqrt(np.mean(cal.after[:, sl] ** 2)))
        floor = float(np.sqrt(np.mean(cal.noise_floor[:, sl] ** 2)))
        ratio = rms / floor if floor > 0 else math.inf
        per_pose = np.linalg.norm(cal.after[:, sl], axis=1) / np.maximum(
            np.linalg.norm(cal.noise_floor[:, sl], axis=1), 1e-300)
        worst = np.argsort(per_pose)[::-1][:3]
        unexplained[name] = {"rms": rms, "noise_floor": floor, "ratio": ratio, "explained": bool(ratio <= ratio_lim),
                             "worst_poses": [int(i) for i in worst]}
        if ratio > ratio_lim:
            where = ", ".join(f"pose {i} (tilt {recs[i].tilt_deg:.0f} deg toward {recs[i].azimuth_deg:.0f} deg, "
                              f"{np.linalg.norm(cal.after[i, sl]):.3g} {unit})" for i in worst)
            findings.append(
                f"{name}: the residual RMS {rms:.3g} {unit} is {ratio:.1f}x the noise floor {floor:.3g} {unit}: a "
                f"pose-dependent load the gravity model cannot explain (cable drag? a loose mount?); worst: {where}")
        else:
            findings.append(f"{name}: residual RMS {rms:.3g} {unit} is {ratio:.1f}x the noise floor {floor:.3g} "
                            f"{unit}: the model explains the readings to the noise")
    cal.findings = findings
    cal.unexplained = unexplained


def _identify_mount(cal: GravityCalibration, cfg: Config, mount: SensorMount) -> None:
    """The sensor's rotation on the tool from the recorded forces, against the configured one."""
    Rt = [pose_to_matrix(r.tcp_pose)[0] for r in cal.records]
    try:
        res = grav.identify_mount_rotation(Rt, [r.mean[:3] for r in cal.records], cal.g,
                                           [r.count for r in cal.records], cfg.gravity.max_condition_number)
    except grav.GravityIdentificationError as exc:
        cal.findings.append(f"mount: not identified: {exc}")
        return
    angle = res.angle_to_deg(mount.tcp_R_sensor)
    home_R_tcp, _ = pose_to_matrix(cfg.robot.home_tcp_pose)
    zyx = matrix_to_euler_zyx(home_R_tcp @ res.tcp_R_sensor)
    cal.mount = {"tcp_R_sensor": res.tcp_R_sensor.tolist(), "wrist_zyx_rad": list(zyx), "angle_to_configured_deg":
                 angle, "mass_kg": res.mass_kg, "rms_force_n": res.rms_force_n,
                 "condition_number": res.condition_number}
    if angle > cfg.calibration.mount_tolerance_deg:
        cal.findings.append(
            f"mount: the sensor is turned {angle:.2f} deg from frames.wrist_zyx_rad; the forces say "
            f"frames.wrist_zyx_rad = [{', '.join(f'{v:.5f}' for v in zyx)}]: set it and calibrate again (the "
            "parameters above assume the configured mount)")
    else:
        cal.findings.append(f"mount: the identified sensor rotation is {angle:.2f} deg from frames.wrist_zyx_rad "
                            f"(within {cfg.calibration.mount_tolerance_deg} deg)")


def run_gravity_calibration(
    rig: CalibrationRig,
    cfg: Config,
    *,
    plan: PosePlan | None = None,
    samples: int | None = None,
    settle_s: float | None = None,
    zeroed_at_home: bool = False,
    identify_mount: bool | None = None,
    progress: Callable[[int, int, PoseRecord], None] | None = None,
) -> GravityCalibration:
    """Visit the plan's poses (default :func:`plan_poses`), record, identify both models, analyse.

    The plan is checked before the first move (a refused set raises :class:`CalibrationError` and the
    robot does not move). With ``zeroed_at_home`` the sensor's own zero is sent at the home pose first,
    as the seed did; otherwise the readings are raw.
    """
    wall0 = time.perf_counter()
    plan = plan_poses(cfg) if plan is None else plan
    cc = cfg.calibration
    n = cc.samples_per_pose if samples is None else int(samples)
    settle = cc.settle_s if settle_s is None else float(settle_s)
    if n < 2:
        raise CalibrationError(f"--samples {n}: need at least 2 samples per pose (the stillness check needs scatter)")
    mount = SensorMount.from_config(cfg.frames, "wrist", cfg.robot.home_tcp_pose)
    records: list[PoseRecord] = []
    K = len(plan.poses)
    for i in range(K):
        if i == 0 and zeroed_at_home:
            rig.move_linear(plan.poses[0], cc.speed, cc.accel)
            wait_still(rig, cfg, settle)
            rig.zero_sensor()
        rec = record_pose(rig, cfg, mount, i, plan.poses[i], n, settle, bool(plan.holdout[i]))
        rec = PoseRecord(**{**rec.__dict__, "spin_deg": float(plan.spin_deg[i])})
        records.append(rec)
        if progress is not None:
            progress(i, K, rec)
    g = cfg.gravity
    kw = dict(g=g.g_mps2, min_poses=g.min_poses, max_condition_number=g.max_condition_number)
    fit = [r for r in records if not r.holdout]
    try:
        ten = grav.identify_ten_param([grav.GravitySample(r.base_R_sensor, r.mean, r.count) for r in fit], **kw)
        home = records[0]
        seed = grav.identify_seed([grav.GravitySample(r.base_R_sensor, r.mean - home.mean, r.count) for r in fit[1:]],
                                  home.base_R_sensor, **kw)
    except grav.GravityIdentificationError as exc:
        raise CalibrationError(f"identification failed on the measured poses: {exc}") from None
    cal = GravityCalibration(plan, records, ten, seed, bool(zeroed_at_home), n, settle, rig.robot_name,
                             rig.sensor_name, _now(), g.g_mps2)
    _analyse(cal, cfg)
    if cc.identify_mount if identify_mount is None else identify_mount:
        _identify_mount(cal, cfg, mount)
    cal.wall_s = time.perf_counter() - wall0
    return cal

