"""The report folder: the calibration file, a text report, the residual plots and a JSON summary."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

from powersteer.calibrate.file import write_calibration_file
from powersteer.calibrate.gravity import GravityCalibration
from powersteer.config import Config

__all__ = ["default_out_dir", "report_text", "write_report"]


def default_out_dir(cfg: Config) -> Path:
    return Path(cfg.calibration.out_dir) / datetime.now().strftime("%Y%m%d-%H%M%S")


def report_text(cal: GravityCalibration) -> str:
    """The printed report: pose set, parameters ± standard error, fit quality, findings."""
    lines = [f"gravity calibration {cal.date}: robot {cal.robot_name}, sensor {cal.sensor_name}",
             f"readings {'zeroed at home (sensor zero command)' if cal.zeroed_at_home else 'raw (not zeroed)'}, "
             f"{cal.samples_per_pose} samples per pose, settle {cal.settle_s:g} s, {cal.wall_s:.1f} s wall time",
             cal.plan.describe(), "", cal.table(), ""]
    lines += [f"- {f}" for f in cal.findings]
    return "\n".join(lines) + "\n"


def write_report(cal: GravityCalibration, out_dir: str | Path, calibration_file: str | Path | None = None,
                 plots: bool = True) -> dict[str, str]:
    """Write the calibration file (default ``out_dir/calibration.toml``), ``report.txt``, ``summary.json``
    and the two plots; return their paths."""
    import json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"calibration_file": str(write_calibration_file(calibration_file or out / "calibration.toml", cal))}
    (out / "report.txt").write_text(report_text(cal), encoding="utf-8")
    paths["report"] = str(out / "report.txt")
    if plots:
        from powersteer.analysis.calibration_plots import plot_pose_residuals, plot_residual_radar

        plot_pose_residuals(cal.before, cal.after, cal.holdout, cal.noise_floor, out / "residuals_per_pose.png")
        plot_residual_radar([r.azimuth_deg for r in cal.records], [r.tilt_deg for r in cal.records], cal.after,
                            cal.noise_floor, out / "residual_radar.png", holdout=cal.holdout)
        paths["residuals_plot"] = str(out / "residuals_per_pose.png")
        paths["radar_plot"] = str(out / "residual_radar.png")
    summary = {**cal.summary(), "files": paths}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    paths["summary"] = str(out / "summary.json")
    return paths

