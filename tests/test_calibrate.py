"""Calibration on the digital twin: bias (rebias anywhere, bumpless) and gravity identification.

Known answers come from the twin's configuration (tool mass and centre of mass, sensor bias, the
sensor's own zero offset) and its noise-free truth; the tolerances are the issue's acceptance figures.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from powersteer.calibrate import (
    CalibrationError,
    TwinRig,
    apply_calibration,
    apply_calibration_to_twin,
    measure_bias,
    plan_from_poses,
    plan_poses,
    read_calibration_file,
    run_gravity_calibration,
    save_bias,
    tilted_pose,
    write_report,
)
from powersteer.config import Config, ConfigError
from powersteer.core import gravity as grav
from powersteer.core.frames import SensorMount, pose_to_matrix
from powersteer.twin import Twin

# the acceptance figures
MASS_REL = 0.01
COM_ABS_M = 0.002
FORCE_BIAS_N = 0.05
TORQUE_BIAS_NM = 0.005
HOLDOUT_FORCE_N = 0.2
HOLDOUT_TORQUE_NM = 0.02


def _twin(cfg: Config, seed: int = 0) -> Twin:
    tw = Twin(cfg, "static", seed=seed, phantom=False)
    tw.hold_scenario()
    return tw


def _fast(cfg: Config) -> Config:
    """Quicker moves for the smaller runs (the full run keeps the default speed)."""
    cfg.calibration.speed = 0.25
    cfg.calibration.accel = 1.0
    return cfg


def _check_ten_param(cal, mass, com, fbias, tbias) -> None:
    t = cal.ten_param
    assert t.mass_kg == pytest.approx(mass, rel=MASS_REL)
    np.testing.assert_allclose(t.com_m, com, atol=COM_ABS_M)
    np.testing.assert_allclose(t.force_bias_n, fbias, atol=FORCE_BIAS_N)
    np.testing.assert_allclose(t.torque_bias_nm, tbias, atol=TORQUE_BIAS_NM)
    assert cal.holdout_rms_force_n <= HOLDOUT_FORCE_N
    assert cal.holdout_rms_torque_nm <= HOLDOUT_TORQUE_NM


# --------------------------------------------------------------------------------------------
# The full run: default tool, seed-level noise, 32 poses x 1000 samples, raw readings
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def full_run():
    cfg = Config()
    tw = _twin(cfg)
    cal = run_gravity_calibration(TwinRig(tw), cfg)
    return cfg, tw, cal


def test_full_calibration_default_tool(full_run):
    """The whole default run (its speed, robot seconds per wall second, is in benchmarks/calibration.py)."""
    cfg, tw, cal = full_run
    tool = cfg.twin.tool
    assert len(cal.records) == 32 and cal.samples_per_pose == 1000 and int(cal.holdout.sum()) == 4
    # the twin's sensor is un-biased: the ten-parameter biases are zero
    _check_ten_param(cal, tool.mass_kg, tool.com_wrist_m, np.zeros(3), np.zeros(3))
    # the standard errors are honest: each error within 4 sigma
    t = cal.ten_param
    assert abs(t.mass_kg - tool.mass_kg) < 4 * t.mass_se_kg
    assert np.all(np.abs(t.com_m - tool.com_wrist_m) < 4 * t.com_se_m)
    # fit residual at the noise floor (nothing unexplained)
    assert cal.unexplained["force"]["ratio"] < cfg.calibration.unexplained_ratio
    assert cal.unexplained["torque"]["ratio"] < cfg.calibration.unexplained_ratio
    assert all("explains the readings to the noise" in f for f in cal.findings)
    # the seed's model has no c_z: with the tool's 7 cm c_z its torque residual is ~ m g |c_z| sin(tilt)
    assert cal.seed.parameters[0] == pytest.approx(tool.mass_kg * 9.81, rel=MASS_REL)
    assert cal.seed_holdout_rms_torque_nm > 10 * cal.holdout_rms_torque_nm
    # 32 x 1000 samples at 100 Hz is 320 s of readings alone, plus the moves between the poses
    assert tw.time > 320.0


def test_report_file_and_apply_calibration(full_run, tmp_path):
    cfg, tw, cal = full_run
    files = write_report(cal, tmp_path / "rep")
    for key in ("calibration_file", "report", "residuals_plot", "radar_plot", "summary"):
        assert (tmp_path / "rep").joinpath(files[key].rsplit("/", 1)[-1]).stat().st_size > 0
    doc = read_calibration_file(files["calibration_file"])
    assert doc["meta"]["poses"] == 32 and doc["meta"]["robot"] == "twin"
    assert np.array(doc["residuals"]["after_ten_param"]).shape == (32, 6)
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    for key in ("mass_kg", "com_m", "force_bias_n", "torque_bias_nm", "condition_number", "holdout_rms_force_n",
                "holdout_rms_torque_nm", "weight_n", "com_xy_m"):
        assert key in summary
    assert len(summary["com_m"]) == 3 and len(summary["com_xy_m"]) == 2
    # a config pointing at the file gets the identified model; from_config rebuilds it exactly
    c2 = Config()
    c2.gravity.calibration_file = files["calibration_file"]
    applied = apply_calibration(c2)
    assert applied.gravity.mass_kg == pytest.approx(cal.ten_param.mass_kg, rel=1e-12)
    assert applied.gravity.zeroed_at_home is False
    home = SensorMount.from_config(applied.frames, "wrist", applied.robot.home_tcp_pose).base_R_sensor_home
    model = grav.from_config(applied.gravity, home)
    ident = cal.ten_param.to_model()
    for r in cal.records:
        np.testing.assert_allclose(model.expected_wrench(r.base_R_sensor), ident.expected_wrench(r.base_R_sensor),
                                   atol=1e-12)
    # the seed model from the same file
    c2.gravity.model = "seed"
    seed_cfg = apply_calibration(c2)
    assert seed_cfg.gravity.model == "seed"
    assert seed_cfg.gravity.mass_kg * 9.81 == pytest.approx(cal.seed.parameters[0], rel=1e-12)
    # no file set: unchanged
    assert apply_calibration(Config()) == Config()
    # a config whose sensor frame differs from the calibration's is refused (the numbers are in another frame)
    c3 = Config()
    c3.frames.wrist_zyx_rad = (0.0, 0.0, 0.0)
    with pytest.raises(ConfigError, match="calibrate again"):
        apply_calibration(c3, files["calibration_file"])
    # a twin of the calibrated tool reads what the identified model predicts
    twin_cfg = apply_calibration_to_twin(Config(), files["calibration_file"])
    assert twin_cfg.twin.tool.mass_kg == pytest.approx(cal.ten_param.mass_kg, rel=1e-12)
    tw2 = _twin(twin_cfg)
    tw2.set_noise(False)
    tw2.advance(0.05)
    tr = tw2.truth()
    np.testing.assert_allclose(tr["wrist_wrench_sensor"] + np.asarray(twin_cfg.twin.wrist.bias),
                               ident.expected_wrench(tr["base_R_wrist"]), atol=1e-9)


# --------------------------------------------------------------------------------------------
# Other tools, raw and zeroed at home
# --------------------------------------------------------------------------------------------
def test_other_tool_raw_with_sensor_bias():
    cfg = _fast(Config())
    cfg.twin.tool.mass_kg = 0.9
    cfg.twin.tool.com_wrist_m = (0.02, -0.015, -0.09)
    cfg.twin.wrist.bias = (0.8, -0.5, 1.2, 0.03, -0.02, 0.01)
    tw = _twin(cfg, seed=3)
    cal = run_gravity_calibration(TwinRig(tw), cfg, plan=plan_poses(cfg, 16, 2), samples=300, settle_s=1.0,
                                  identify_mount=True)
    b = np.asarray(cfg.twin.wrist.bias)
    _check_ten_param(cal, 0.9, (0.02, -0.015, -0.09), b[:3], b[3:])
    assert cal.unexplained["torque"]["ratio"] < cfg.calibration.unexplained_ratio
    # the configured mount is the twin's: the forces agree with it to their noise (a noise-free twin gives
    # 0.02 deg, the sensor's rounding; pose means of 300 samples ~0.2-0.4 deg, mostly about the tool axis)
    assert cal.mount["angle_to_configured_deg"] < 0.6
    assert not any(f.startswith("mount: the sensor is turned") for f in cal.findings)
    assert cal.mount["mass_kg"] == pytest.approx(0.9, rel=MASS_REL)


def test_a_misconfigured_sensor_mount_is_found():
    """The twin's sensor is mounted as frames.wrist_zyx_rad says; the calibration is told 3 deg otherwise."""
    cfg = _fast(Config())
    tw = _twin(cfg, seed=6)
    true_zyx = np.asarray(cfg.frames.wrist_zyx_rad)
    told = _fast(Config())
    told.frames.wrist_zyx_rad = tuple(true_zyx + np.array([math.radians(3.0), 0.0, 0.0]))
    cal = run_gravity_calibration(TwinRig(tw), told, plan=plan_poses(told, 12, 1), samples=200, settle_s=0.5,
                                  identify_mount=True)
    assert cal.mount["angle_to_configured_deg"] == pytest.approx(3.0, abs=0.6)
    np.testing.assert_allclose(cal.mount["wrist_zyx_rad"], true_zyx, atol=math.radians(0.6))
    assert any(f.startswith("mount: the sensor is turned") for f in cal.findings)


def test_other_tool_zeroed_at_home_and_the_seed_model():
    """The seed's procedure: the sensor's own zero at home. The tool's c_z is 0 here, so the seed's
    (weight, c_x, c_y) model is complete and must recover the tool too."""
    cfg = _fast(Config())
    cfg.twin.tool.mass_kg = 0.3
    cfg.twin.tool.probe_mass_kg = 0.1
    cfg.twin.tool.com_wrist_m = (-0.006, 0.011, 0.0)
    cfg.twin.wrist.bias = (-0.4, 0.6, -0.9, -0.02, 0.015, 0.005)
    tw = _twin(cfg, seed=5)
    cal = run_gravity_calibration(TwinRig(tw), cfg, plan=plan_poses(cfg, 16, 2), samples=300, settle_s=1.0,
                                  zeroed_at_home=True)
    # the readings are raw + bias - offset, with offset the reading the zero command copied
    eff = np.asarray(cfg.twin.wrist.bias) - tw.wrist.offset
    assert np.linalg.norm(tw.wrist.offset[:3]) > 2.0  # the zero really happened (it holds the tool's weight)
    _check_ten_param(cal, 0.3, (-0.006, 0.011, 0.0), eff[:3], eff[3:])
    s = cal.seed
    assert s.parameters[0] == pytest.approx(0.3 * 9.81, rel=MASS_REL)
    np.testing.assert_allclose(s.com_m[:2], (-0.006, 0.011), atol=COM_ABS_M)
    assert cal.seed_holdout_rms_force_n <= HOLDOUT_FORCE_N and cal.seed_holdout_rms_torque_nm <= HOLDOUT_TORQUE_NM
    # stored for a zeroed sensor: biases beyond the home zero; from_config rebuilds the identified model
    vals = cal.gravity_config_values()
    assert vals["zeroed_at_home"] is True
    c2 = Config()
    c2.gravity = c2.gravity.model_copy(update=vals)
    model = grav.from_config(c2.gravity, cal.base_R_sensor_home)
    for r in cal.records:
        np.testing.assert_allclose(model.expected_wrench(r.base_R_sensor),
                                   cal.ten_param.to_model().expected_wrench(r.base_R_sensor), atol=1e-9)


# --------------------------------------------------------------------------------------------
# Cable drag: residual structure beyond the noise floor, and where
# --------------------------------------------------------------------------------------------
def test_cable_drag_is_reported_as_unexplained_with_the_worst_orientations(tmp_path):
    cfg = _fast(Config())
    cfg.twin.wrist.cable.enabled = True
    tw = _twin(cfg, seed=1)
    cal = run_gravity_calibration(TwinRig(tw), cfg, plan=plan_poses(cfg, 16, 2), samples=300, settle_s=1.0)
    tq = cal.unexplained["torque"]
    assert not tq["explained"] and tq["ratio"] > cfg.calibration.unexplained_ratio
    assert any(f.startswith("torque") and "cannot explain" in f for f in cal.findings)
    # the twin's cable twists with joint 6: the unexplained torque is about the tool axis, and the worst
    # poses are those with joint 6 turned furthest from home
    dq6 = np.abs(np.array([r.q[5] for r in cal.records]) - tw.q_home[5])
    res = np.linalg.norm(cal.after[:, 3:], axis=1)
    assert np.corrcoef(dq6, res)[0, 1] > 0.7
    rank = np.argsort(dq6)[::-1]
    assert set(tq["worst_poses"]) <= set(rank[: len(rank) // 2].tolist())
    tz = np.sqrt(np.mean(cal.after[:, 5] ** 2))
    txy = np.sqrt(np.mean(cal.after[:, 3:5] ** 2))
    assert tz > 2 * txy
    files = write_report(cal, tmp_path)
    assert "cannot explain" in (tmp_path / "report.txt").read_text()
    assert files["radar_plot"].endswith("residual_radar.png")


# --------------------------------------------------------------------------------------------
# Refusing pose sets before the robot moves
# --------------------------------------------------------------------------------------------
class _NoMoveRig(TwinRig):
    def move_linear(self, pose6, speed, accel):  # noqa: ANN001
        raise AssertionError("the robot moved")


def test_degenerate_pose_sets_are_refused_with_the_reason():
    cfg = Config()
    home = np.asarray(cfg.robot.home_tcp_pose)
    pivot = cfg.calibration.pivot_tcp_m
    # turning about the vertical: the gravity direction in the sensor never changes
    spins = [tilted_pose(home, 0.0, 0.0, a, pivot) for a in np.linspace(-1.0, 1.0, 12)]
    with pytest.raises(CalibrationError, match="refused before moving.*only one gravity direction"):
        plan_from_poses(cfg, spins)
    # small tilts about one horizontal axis: ill-conditioned
    arc = [tilted_pose(home, a, 0.0, 0.0, pivot) for a in np.radians(np.linspace(-8.0, 8.0, 12))]
    arc[0], arc[6] = arc[6], arc[0]  # home (tilt 0) first
    with pytest.raises(CalibrationError, match="condition number .* exceeds the limit"):
        plan_from_poses(cfg, arc)
    # a pose outside the workspace box
    cfg.safety.workspace_max_m = (0.8, 0.8, 0.36)
    with pytest.raises(CalibrationError, match="outside the workspace"):
        plan_poses(cfg)


def test_cli_refuses_before_building_the_robot(capsys):
    from powersteer.cli import main

    rc = main(["calibrate", "gravity", "--sim", "--max-tilt", "1", "--poses", "8"])
    err = capsys.readouterr().err
    assert rc == 1 and "refused before moving" in err and "condition number" in err
    assert "pose 1/" not in err


def test_cli_gravity_json(tmp_path, capsys):
    from powersteer.cli import main

    rc = main(["calibrate", "gravity", "--sim", "--poses", "8", "--samples", "100", "--holdout", "1",
               "--settle", "0.5", "--out", str(tmp_path), "--no-plots", "--json",
               "--set", "calibration.speed=0.25", "--set", "twin.tool.mass_kg=0.6"])
    out = capsys.readouterr().out
    assert rc == 0
    s = json.loads(out)
    assert s["mass_kg"] == pytest.approx(0.6, rel=0.02)
    assert len(s["com_m"]) == 3 and len(s["force_bias_n"]) == 3 and len(s["torque_bias_nm"]) == 3
    assert s["weight_n"] == pytest.approx(0.6 * 9.81, rel=0.02) and len(s["com_xy_m"]) == 2
    assert s["condition_number"] < 20 and s["holdout_rms_force_n"] < HOLDOUT_FORCE_N
    assert (tmp_path / "calibration.toml").is_file()


# --------------------------------------------------------------------------------------------
# Bias: at home, anywhere with a gravity model, bumpless; refused with a hand on the tool
# --------------------------------------------------------------------------------------------
def _true_model(cfg: Config) -> grav.TenParamGravityModel:
    b = np.asarray(cfg.twin.wrist.bias)
    return grav.TenParamGravityModel(cfg.twin.tool.mass_kg, cfg.twin.tool.com_wrist_m, b[:3], b[3:],
                                     cfg.twin.physics.gravity_mps2)


def _compensated_mean(rig: TwinRig, cfg: Config, model, offset, n: int = 500) -> np.ndarray:
    mount = SensorMount.from_config(cfg.frames, "wrist", cfg.robot.home_tcp_pose)
    R = mount.base_R_sensor(pose_to_matrix(rig.robot_state().tcp_pose)[0])
    W = rig.read_wrench(n, 60.0)
    return np.mean([model.compensate(w - offset, R) for w in W], axis=0)


def test_rebias_at_a_tilted_pose_is_bumpless_with_a_gravity_model():
    cfg = Config()
    tw = _twin(cfg, seed=2)
    rig = TwinRig(tw)
    model = _true_model(cfg)
    # at home first
    b0 = measure_bias(rig, cfg, 500, model)
    np.testing.assert_allclose(b0.offset, 0.0, atol=0.05)
    # tilt 45 deg, and let the sensor drift meanwhile
    rig.move_linear(tilted_pose(cfg.robot.home_tcp_pose, math.radians(45), 0.7, 0.3, cfg.calibration.pivot_tcp_m),
                    0.25, 1.0)
    drift = np.array([0.3, -0.2, 0.15, 0.01, -0.005, 0.008])
    tw.wrist.bias = tw.wrist.bias + drift
    before = _compensated_mean(rig, cfg, model, b0.offset)
    np.testing.assert_allclose(before, drift, atol=0.05)  # the old offset shows the drift, nothing more
    b1 = measure_bias(rig, cfg, 500, model, previous_offset=b0.offset)
    after = _compensated_mean(rig, cfg, model, b1.offset)
    # re-zeroed at the tilt: compensated wrench zero, the switch changed it by the drift only
    np.testing.assert_allclose(after, 0.0, atol=0.05)
    np.testing.assert_allclose(b1.step, -drift, atol=0.05)
    np.testing.assert_allclose(b1.offset, b0.offset + drift, atol=0.05)
    # and it stays right back at home
    rig.move_linear(cfg.robot.home_tcp_pose, 0.25, 1.0)
    rig.wait(1.0)
    np.testing.assert_allclose(_compensated_mean(rig, cfg, model, b1.offset), 0.0, atol=0.05)
    # the seed's zeroed-at-home model: re-zeroing at the tilt through it is right back at home, while a
    # plain mean there (no model) builds the weight change into the offset: a jump of m g |u_home - u_tilt|
    R_home = SensorMount.from_config(cfg.frames, "wrist", cfg.robot.home_tcp_pose).base_R_sensor_home
    seed_model = grav.SeedGravityModel(cfg.twin.tool.mass_kg * 9.81, cfg.twin.tool.com_wrist_m, R_home)
    tilt = tilted_pose(cfg.robot.home_tcp_pose, math.radians(45), 0.7, 0.3, cfg.calibration.pivot_tcp_m)
    rig.move_linear(tilt, 0.25, 1.0)
    with_model = measure_bias(rig, cfg, 500, seed_model)
    naive = measure_bias(rig, cfg, 500, grav.NullGravityModel())
    rig.move_linear(cfg.robot.home_tcp_pose, 0.25, 1.0)
    rig.wait(1.0)
    np.testing.assert_allclose(_compensated_mean(rig, cfg, seed_model, with_model.offset), 0.0, atol=0.05)
    jump = _compensated_mean(rig, cfg, seed_model, naive.offset)
    expected_jump = 9.81 * cfg.twin.tool.mass_kg * 2 * math.sin(math.radians(45) / 2)
    assert np.linalg.norm(jump[:3]) == pytest.approx(expected_jump, rel=0.03)


class _TremorRig(TwinRig):
    """A hand left on the tool: a 3 N, 2 Hz tremor on top of the readings."""

    def read_wrench(self, n, timeout_s):  # noqa: ANN001
        W = super().read_wrench(n, timeout_s)
        t = np.arange(n) / self.rate_hz
        W[:, 0] += 3.0 * np.sin(2 * np.pi * 2.0 * t)
        return W


def test_bias_and_poses_refused_with_a_hand_on_the_tool():
    cfg = Config()
    rig = _TremorRig(_twin(cfg))
    with pytest.raises(CalibrationError, match="not still: std on axis Fx"):
        measure_bias(rig, cfg, 200)
    cfg.calibration.pose_retries = 0
    with pytest.raises(CalibrationError, match="pose 0: the readings were not still.*Fx std"):
        run_gravity_calibration(rig, cfg, plan=plan_poses(cfg, 8, 1), samples=100, settle_s=0.1)


def test_cli_bias_at_home_saves_into_the_calibration_file(tmp_path, capsys):
    from powersteer.cli import main

    path = tmp_path / "cal.toml"
    rc = main(["calibrate", "bias", "--sim", "--samples", "300", "--file", str(path), "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    # the default model reads zero at home (zeroed_at_home): the offset is the plain mean, the tool's
    # weight as the un-zeroed twin sensor reads it at home
    cfg = Config()
    tw = _twin(cfg)
    tw.advance(0.1)
    truth = tw.truth()["wrist_wrench_sensor"]
    np.testing.assert_allclose(out["offset"], truth, atol=0.06)
    doc = read_calibration_file(path, require_gravity=False)
    np.testing.assert_allclose(doc["bias"]["offset"], out["offset"])
    # a second bias is stored over it and reports the step against the first
    b = measure_bias(TwinRig(tw), cfg, 300, previous_offset=doc["bias"]["offset"])
    save_bias(path, b)
    doc2 = read_calibration_file(path, require_gravity=False)
    np.testing.assert_allclose(doc2["bias"]["step"], np.asarray(out["offset"]) - b.offset)
    assert np.max(np.abs(doc2["bias"]["step"])) < 0.1
