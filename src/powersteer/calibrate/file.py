"""The calibration file (TOML): write, read, and apply it to a configuration."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from powersteer.calibrate._common import FILE_FORMAT
from powersteer.calibrate.bias import BiasCalibration
from powersteer.calibrate.gravity import GravityCalibration
from powersteer.config import Config, ConfigError
from powersteer.core.frames import (
    SensorMount,
)

__all__ = [
    "apply_calibration", "apply_calibration_to_twin", "read_calibration_file", "save_bias", "write_calibration_file"
]


def _toml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(f)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, np.ndarray):
        return _toml(v.tolist())
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _dump(doc: dict, header: str) -> str:
    out = [header]
    for section, body in doc.items():
        out.append("")
        out.append(f"[{section}]")
        for k, v in body.items():
            out.append(f"{k} = {_toml(v)}")
    return "\n".join(out) + "\n"


def _calibration_doc(cal: GravityCalibration) -> dict:
    t, s = cal.ten_param, cal.seed
    recs = cal.records
    return {
        "meta": {
            "format": FILE_FORMAT, "date": cal.date, "robot": cal.robot_name, "sensor": cal.sensor_name,
            "poses": len(recs), "holdout": int(cal.holdout.sum()), "samples_per_pose": cal.samples_per_pose,
            "settle_s": cal.settle_s, "zeroed_at_home": cal.zeroed_at_home, "g_mps2": cal.g,
            "base_R_sensor_home": cal.base_R_sensor_home,
        },
        "gravity": cal.gravity_config_values("ten_param"),
        "ten_param": {
            "mass_kg": t.mass_kg, "mass_se_kg": t.mass_se_kg, "com_m": t.com_m, "com_se_m": t.com_se_m,
            "force_bias_n": t.force_bias_n, "force_bias_se_n": t.standard_errors[4:7],
            "torque_bias_nm": t.torque_bias_nm, "torque_bias_se_nm": t.standard_errors[7:10],
            "condition_number": t.condition_number, "rms_force_n": t.rms_force_n, "rms_torque_nm": t.rms_torque_nm,
            "sigma_force_n": t.sigma_force_n, "sigma_torque_nm": t.sigma_torque_nm,
            "holdout_rms_force_n": cal.holdout_rms_force_n, "holdout_rms_torque_nm": cal.holdout_rms_torque_nm,
        },
        "seed": {
            **cal.gravity_config_values("seed"),
            "weight_n": float(s.parameters[0]), "weight_se_n": float(s.standard_errors[0]),
            "com_xy_m": s.com_m[:2], "com_xy_se_m": s.com_se_m[:2], "condition_number": s.condition_number,
            "rms_force_n": s.rms_force_n, "rms_torque_nm": s.rms_torque_nm,
            "holdout_rms_force_n": cal.seed_holdout_rms_force_n,
            "holdout_rms_torque_nm": cal.seed_holdout_rms_torque_nm,
        },
        "residuals": {
            "holdout": [bool(r.holdout) for r in recs],
            "tcp_pose": [r.tcp_pose for r in recs],
            "tilt_deg": [r.tilt_deg for r in recs], "azimuth_deg": [r.azimuth_deg for r in recs],
            "spin_deg": [r.spin_deg for r in recs],
            "mean_wrench": [r.mean for r in recs], "std_wrench": [r.std for r in recs],
            "before": cal.before, "after_ten_param": cal.after, "after_seed": cal.after_seed,
            "noise_floor": cal.noise_floor,
            "force_ratio_to_noise": cal.unexplained["force"]["ratio"],
            "torque_ratio_to_noise": cal.unexplained["torque"]["ratio"],
            "findings": cal.findings,
        },
    }


def write_calibration_file(path: str | Path, cal: GravityCalibration) -> Path:
    """Write (or replace the gravity part of) the calibration file; a ``[bias]`` section already there is kept."""
    p = Path(path)
    doc = _calibration_doc(cal)
    if cal.mount is not None:
        doc["mount"] = cal.mount
    if p.is_file():
        old = read_calibration_file(p, require_gravity=False)
        if "bias" in old:
            doc["bias"] = old["bias"]
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(_dump(doc, "# powersteer calibration (powersteer calibrate); [gravity] is what apply_calibration "
                             "uses"), encoding="utf-8")
    return p


def save_bias(path: str | Path, bias: BiasCalibration) -> Path:
    """Store the bias in the calibration file's ``[bias]`` section (the file is created if missing)."""
    p = Path(path)
    doc = read_calibration_file(p, require_gravity=False) if p.is_file() else {}
    doc.setdefault("meta", {"format": FILE_FORMAT})
    doc["bias"] = bias.to_dict()
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(_dump(doc, "# powersteer calibration (powersteer calibrate)"), encoding="utf-8")
    return p


def read_calibration_file(path: str | Path, require_gravity: bool = True) -> dict:
    """The calibration file as a dict; ConfigError when missing, not TOML, or of another format."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"gravity.calibration_file = {str(p)!r}: no such file; run 'powersteer calibrate gravity' "
                          "or clear the key")
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: not a valid calibration file (TOML): {exc}") from None
    fmt = doc.get("meta", {}).get("format")
    if fmt != FILE_FORMAT:
        raise ConfigError(f"{p}: calibration file format {fmt!r}, expected {FILE_FORMAT}; calibrate again")
    if require_gravity and "gravity" not in doc:
        raise ConfigError(f"{p}: has no [gravity] section (only a bias?); run 'powersteer calibrate gravity'")
    return doc


#: the sensor's home orientation in the file and in the configuration must agree to this (rotation-matrix
#: entries; the file holds the orientation measured at the home pose, ~1e-6 from the commanded one)
_HOME_R_TOL = 1e-3


def _check_same_mount(cfg: Config, doc: dict, path: str | Path) -> None:
    R_file = doc.get("meta", {}).get("base_R_sensor_home")
    if R_file is None:
        return
    R_cfg = SensorMount.from_config(cfg.frames, "wrist", cfg.robot.home_tcp_pose).base_R_sensor_home
    if np.max(np.abs(np.asarray(R_file, dtype=float) - R_cfg)) > _HOME_R_TOL:
        raise ConfigError(
            f"{path}: calibrated with the wrist sensor at home as {np.round(R_file, 4).tolist()} (base_R_sensor), "
            f"but frames.wrist_zyx_rad / robot.home_tcp_pose now give {np.round(R_cfg, 4).tolist()}; the "
            "parameters are in another frame: calibrate again or restore those keys")


def apply_calibration_to_twin(cfg: Config, path: str | Path) -> Config:
    """``cfg`` with the twin's tool (mass, centre of mass) and, for a raw calibration, its wrist-sensor bias
    taken from the calibration file's ten-parameter model: a twin of the calibrated robot's tool."""
    doc = read_calibration_file(path)
    _check_same_mount(cfg, doc, path)
    t = doc["ten_param"]
    data = cfg.model_dump()
    data["twin"]["tool"]["mass_kg"] = t["mass_kg"]
    data["twin"]["tool"]["com_wrist_m"] = t["com_m"]
    if not doc["meta"].get("zeroed_at_home", False):
        data["twin"]["wrist"]["bias"] = list(t["force_bias_n"]) + list(t["torque_bias_nm"])
    from powersteer.config import config_from_dict

    return config_from_dict(data, f"{path} (calibration, for the twin)")


def apply_calibration(cfg: Config, path: str | Path | None = None) -> Config:
    """``cfg`` with its gravity parameters taken from the calibration file.

    ``path`` defaults to ``cfg.gravity.calibration_file``; when that is empty, ``cfg`` is returned as is.
    The model named by ``cfg.gravity.model`` is taken from the file ('ten_param' from ``[gravity]``,
    'seed' from ``[seed]``); with 'none' nothing changes. The result is validated like any config.
    """
    p = cfg.gravity.calibration_file if path is None else str(path)
    if not p or cfg.gravity.model == "none":
        return cfg
    doc = read_calibration_file(p)
    _check_same_mount(cfg, doc, p)
    section = doc["seed"] if cfg.gravity.model == "seed" else doc["gravity"]
    keys = ("model", "mass_kg", "com_m", "force_bias_n", "torque_bias_nm", "zeroed_at_home")
    missing = [k for k in keys if k not in section]
    if missing:
        raise ConfigError(f"{p}: the calibration lacks {', '.join(missing)}; calibrate again")
    data = cfg.model_dump()
    data["gravity"].update({k: section[k] for k in keys})
    data["gravity"]["calibration_file"] = str(p)
    from powersteer.config import config_from_dict

    return config_from_dict(data, f"{p} (calibration)")

