"""``powersteer collect probe-pairs --robot`` against the emulated bench (wall clock: marked realtime).

The session is ``powersteer run``'s as a dry run: the robot must not move, both sensors are zeroed at its
pose, and each probe sample is paired with the zeroed, gravity-compensated wrist force interpolated to its
arrival and rotated into the probe frame. On the emulated bench with the hand off (the static scenario)
both read their own noise around zero: the reading's spread is the probe sensor's noise, and the
reference's spread per probe axis is the wrist sensor's anisotropic noise (twin.wrist.noise_std) carried
through the mount rotations — which checks the rotation — scaled by one common factor of the linear
interpolation (<= 1).
"""

from __future__ import annotations

import numpy as np
import pytest

from powersteer.cli import main
from powersteer.core.frames import SensorMount, rotvec_to_matrix
from powersteer.correction.data import load_pairs
from powersteer.correction.robot import pairs_from_samples
from powersteer.record import read_log
from test_run_helpers import TEST_OVERRIDES, bench, make_config

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)

pytest.importorskip("rtde_control")

N = 250   # 5 s at the probe's 50 Hz


def test_collect_probe_pairs_on_the_emulated_robot(tmp_path, capsys):
    cfg = make_config()
    with bench(cfg, "static", 0) as emu:
        ep = emu.endpoints()
        pose0 = np.asarray(emu.call("robot_state")["tcp_pose"])
        sets = [a for kv in TEST_OVERRIDES for a in ("--set", kv)]
        code = main(["collect", "probe-pairs", "--robot", ep["robot"], "--wrist", ep["wrist"], "--probe",
                     ep["probe"], "--samples", str(N), "--day", "3", "--out", str(tmp_path / "pairs.npz"),
                     "--log-dir", str(tmp_path / "log"), *sets])
        pose1 = np.asarray(emu.call("robot_state")["tcp_pose"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert f"wrote {N} pairs" in out.out
    # a dry run: the robot held its pose (the twin's own servo noise is far below 0.1 mm)
    np.testing.assert_allclose(pose1[:3], pose0[:3], atol=1e-4)

    pairs = load_pairs(tmp_path / "pairs.npz")
    assert len(pairs) == N and pairs.day == 3 and pairs.meta["source"] == "robot"
    assert np.all(np.isnan(pairs.truth_sensor))
    with pytest.raises(ValueError, match="no truth"):
        pairs.target("truth")
    ok = np.all(np.isfinite(pairs.reference_sensor), axis=1)
    assert ok.sum() >= N - 2                               # at most the first/last beyond the wrist samples
    np.testing.assert_allclose(np.median(np.diff(pairs.t)), 1.0 / cfg.sensors.probe_rate_hz, rtol=0.1)

    # zeroed: both around zero; the reading's spread is the probe sensor's noise
    Y, R = pairs.reading_sensor, pairs.reference_sensor[ok]
    sp = np.asarray(cfg.twin.probe.noise_std_n)
    np.testing.assert_allclose(Y.std(axis=0), sp, rtol=0.25)
    assert np.all(np.abs(Y.mean(axis=0)) < 4 * sp / np.sqrt(N) + 0.01)
    # the reference: the wrist noise through probe_R_wrist at the pose, one common interpolation factor
    base_R_tcp = rotvec_to_matrix(pose0[3:6])
    probe_R_wrist = (SensorMount.from_config(cfg.frames, "probe", cfg.robot.home_tcp_pose).base_R_sensor(base_R_tcp).T
                     @ SensorMount.from_config(cfg.frames, "wrist", cfg.robot.home_tcp_pose).base_R_sensor(base_R_tcp))
    sw = np.asarray(cfg.twin.wrist.noise_std[:3])
    expect = np.sqrt((probe_R_wrist**2) @ sw**2)
    ratio = R.std(axis=0) / expect
    print(f"\nreading std {np.round(Y.std(axis=0), 3)} N (probe noise {sp}); reference std "
          f"{np.round(R.std(axis=0), 3)} N, expected {np.round(expect, 3)} before interpolation "
          f"(ratio {np.round(ratio, 2)})")
    assert np.all((ratio > 0.6) & (ratio < 1.15)), (R.std(axis=0), expect)
    assert np.ptp(ratio) < 0.25 * ratio.mean(), ratio     # the same factor on every axis: the rotation is right
    assert np.all(np.abs(R.mean(axis=0)) < 4 * expect / np.sqrt(N) + 0.02)

    # the session's log is there (a dry run: every command sent was a zero speedL, the would-be ones recorded)
    log = read_log(tmp_path / "log" / "log.mcap")
    assert len(log["/probe/raw"]) >= N
    assert any(text == "armed" for text in log["/events"]["text"])


def test_pairs_from_samples_interpolates_the_wrist_to_the_probe_time_and_rotates():
    """Known answer without a bench: a wrist force ramp, a probe frame turned 90 degrees about z."""

    class _Identity:
        def compensate(self, w, R):
            return np.asarray(w, dtype=float)

    class _Mount:
        def __init__(self, R):
            self.R = R

        def base_R_sensor(self, base_R_tcp):
            return self.R

    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

    class _Ctl:
        wrist_offset = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        probe_offset = np.array([0.5, 0.0, 0.0])
        gravity = _Identity()
        wrist_mount = _Mount(np.eye(3))
        probe_mount = _Mount(Rz)

    wrist = [(0.01 * k, np.array([1.0 + 2.0 * k, 0.0, 0.0, 0.0, 0.0, 0.0])) for k in range(11)]   # 200 N/s in x
    probe = [(0.025, np.array([0.5, 1.0, 0.0])), (0.045, np.array([0.5, 2.0, 0.0])),
             (0.2, np.array([0.5, 0.0, 0.0]))]                                     # the last one after the wrist's
    poses = [(0.0, np.zeros(6))]
    p = pairs_from_samples(_Ctl(), wrist, probe, poses, {"day": 1})
    np.testing.assert_allclose(p.reading_sensor[:2], [[0.0, 1.0, 0.0], [0.0, 2.0, 0.0]])
    # base force (5, 0, 0) at 0.025 s and (9, 0, 0) at 0.045 s; in the probe frame (Rzᵀ): along -y
    np.testing.assert_allclose(p.reference_sensor[:2], [[0.0, -5.0, 0.0], [0.0, -9.0, 0.0]], atol=1e-12)
    assert np.all(np.isnan(p.reference_sensor[2]))
    np.testing.assert_allclose(p.t, [0.0, 0.02, 0.175])
    with pytest.raises(ValueError, match="no probe samples"):
        pairs_from_samples(_Ctl(), wrist, [], poses, {})


def test_collect_on_robot_refuses_without_a_probe_sensor(tmp_path, capsys):
    assert main(["collect", "probe-pairs", "--robot", "127.0.0.1", "--probe", "none",
                 "--out", str(tmp_path / "p.npz")]) == 2
    assert "needs the probe sensor" in capsys.readouterr().err
    assert not (tmp_path / "p.npz").exists()


def test_run_on_the_emulated_robot_corrects_the_probe_and_refits_it_online(tmp_path):
    """powersteer run with probe_correction.file (issue 7, item 5): the session's controller gets the
    correction, and with the online re-fit on, hands off at rest ('agreement': the hand-force estimate is
    below probe_correction.linear.reference_hands_off_n) it re-fits from the wrist at the probe's rate."""
    from powersteer.core.probe_correction import OnlineProbeCorrection
    from powersteer.correction.io import save_correction
    from powersteer.correction.linear import fit_linear
    from powersteer.hardware import EXIT_USAGE
    from test_run_helpers import session

    base = make_config()
    rng = np.random.default_rng(0)
    Y = np.cumsum(rng.normal(scale=0.3, size=(1500, 3)), axis=0)
    lc = base.probe_correction.linear.model_copy(update={"lags": 2})
    path = save_correction(fit_linear(Y, 1.2 * Y, lc, sensor_noise_std_n=(0.05, 0.05, 0.05)), tmp_path / "c.npz")
    with bench(base, "static", 0) as emu:
        bad = make_config(f"probe_correction.file={tmp_path / 'missing.npz'}")
        s = session(bad, emu, tmp_path / "bad", dry_run=True)
        assert s.run() == EXIT_USAGE
        assert any("no such file" in m for m in s.messages), s.messages
        cfg = make_config(f"probe_correction.file={path}", "probe_correction.linear.lags=2",
                          "probe_correction.online.enabled=true")
        s = session(cfg, emu, tmp_path / "good", dry_run=True, seconds=3.0)
        rc = s.run()
        assert rc == 0, "\n".join(s.messages[-10:])
        import gc

        assert gc.get_freeze_count() == 0 and not s._collector.active   # nothing stays frozen after the run
    assert isinstance(s.controller.probe_correction, OnlineProbeCorrection)
    rate = cfg.sensors.probe_rate_hz
    assert 0.7 * 3.0 * rate <= s.controller.probe_refit_steps <= 1.1 * 3.0 * rate + 10, s.controller.probe_refit_steps
