"""Kalman tuning from data: maximum likelihood on the innovations recovers known noise parameters.

Synthetic logs are written with the project's Recorder: a constant-acceleration process driven by white jerk
of known spectral density q (the exact discretisation Q(dt) of literature.md §5.1), plus white measurement
noise of known σ, per axis. The main log holds 10 minutes at 100 Hz on the loop's ``/wrist/compensated``
topic, with different force (N) and torque (N·m) parameters: ``tune kalman`` must recover each channel's σ
and q within 10 %, with consistent innovations (held-out NIS mean in its χ² band, white). Smaller logs check
the sensor-frame topics (``/wrist/raw``, ``/probe/raw``) through the SPEC's mount rotations, a run log's
monotonic clock and the errors of bad input (message, exit code 2).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from powersteer.analysis.tuning import (
    CHANNELS,
    channel_from_log,
    contiguous_segments,
    fit_axis,
    innovation_nll,
    nis_band,
    steady_innovations,
    tune_kalman,
    whiteness,
)
from powersteer.cli import main
from powersteer.commands.tune import CHANNEL_HELP
from powersteer.config import load_config
from powersteer.core.filters import ForceKalman
from powersteer.core.filters.kalman import ca_transition, white_jerk_q
from powersteer.core.types import ProbeSample, WrenchSample
from powersteer.loop import TOPIC_WRIST_COMPENSATED
from powersteer.record import TOPIC_COMMAND, Recorder

DT = 0.01
SIGMA = np.array([0.33, 0.30, 0.09])          # hand force noise, N
Q = np.array([1.0e4, 3.0e3, 1.0e3])          # hand force jerk PSD, N²/s⁵
TORQUE_SIGMA = np.array([0.02, 0.025, 0.015])  # hand torque noise, N·m
TORQUE_Q = np.array([1.0e2, 3.0e2, 50.0])     # N²m²/s⁵
RUN_T0 = 21510.2                              # a run log's first time: the PC's monotonic clock, s


def ca_process(n: int, q: np.ndarray, sigma: np.ndarray, seed: int, dt: float = DT) -> np.ndarray:
    """n samples (n, 3) of a white-jerk CA process plus white noise, per axis."""
    rng = np.random.default_rng(seed)
    A = ca_transition(dt)
    out = np.empty((n, 3))
    for a in range(3):
        L = np.linalg.cholesky(white_jerk_q(dt, q[a]))
        w = rng.standard_normal((n, 3)) @ L.T
        x = np.zeros(3)
        for k in range(n):
            x = A @ x + w[k]
            out[k, a] = x[0]
    return out + rng.standard_normal((n, 3)) * sigma


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.fixture(scope="module")
def synthetic_log(tmp_path_factory):
    n = 60_000  # 10 minutes at 100 Hz: the q estimate's relative standard error is ~4 %
    f = ca_process(n, Q, SIGMA, seed=7)
    tq = ca_process(n, TORQUE_Q, TORQUE_SIGMA, seed=8)
    path = tmp_path_factory.mktemp("tune") / "synthetic.mcap"
    with Recorder(path, metadata={"world": "synthetic CA process"}) as rec:
        for k in range(n):
            rec.write(TOPIC_WRIST_COMPENSATED, 10.0 + k * DT, {"hand_wrench_base": [*f[k], *tq[k]]})
    return path


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    """30.6 s of a still, hands-off wrist sensor as powersteer run records it: /wrist/raw (sensor frame, not
    zeroed: a constant bias) on the PC's monotonic clock, with arrival jitter, and the loop's first event."""
    rng = np.random.default_rng(11)
    n = 3061
    noise = rng.standard_normal((n, 6)) * [0.2, 0.4, 0.1, 0.01, 0.03, 0.02]
    bias = np.array([3.0, -2.0, 14.0, 0.1, 0.2, -0.05])
    t = RUN_T0 + np.arange(n) * DT + rng.uniform(0.0, 0.003, n)   # arrival jitter up to 0.3 periods
    t[0], t[-1] = RUN_T0, RUN_T0 + 30.6
    path = tmp_path_factory.mktemp("tune") / "run.mcap"
    with Recorder(path, metadata={"world": "hardware", "probe": "none"}) as rec:
        rec.event(RUN_T0 - 0.5, "rebias: hands off, robot still")
        for k in range(n):
            rec.wrist_raw(WrenchSample(float(t[k]), k, bias + noise[k]))
    return path


# -- the fit ------------------------------------------------------------------------------------
def test_tune_kalman_recovers_known_noise_parameters_from_a_recorded_log(synthetic_log):
    d = channel_from_log(synthetic_log)
    assert d.topic == TOPIC_WRIST_COMPENSATED and d.values.shape == (60_000, 3) and d.seq is None
    fits = tune_kalman(d.t, d.values, seq=d.seq)
    for fit, s, q in zip(fits, SIGMA, Q, strict=True):
        assert fit.dt == pytest.approx(DT, rel=1e-9) and fit.segments == 1
        assert fit.sigma == pytest.approx(s, rel=0.10)
        assert fit.q == pytest.approx(q, rel=0.10)
        assert fit.converged
        lo, hi = fit.nis_band
        assert lo <= fit.nis_mean <= hi            # held-out: the other half's innovations are consistent
        assert fit.whiteness_outside <= 0.1        # and white (about 5 % expected outside the band)
        assert fit.consistent


def test_held_out_nis_flags_noise_that_changes_within_the_data():
    """At the ML σ the fitted data's own NIS mean is 1 identically; the held-out NIS is not: noise 1.5x
    larger in the last 40 % (a hand on the tool) puts it far above the band, while whiteness misses it."""
    f = ca_process(20_000, Q, SIGMA, seed=4)[:, 0]
    steady = fit_axis(f, DT)
    assert steady.consistent and steady.nis_mean == pytest.approx(1.0, abs=0.01)
    y, S = steady_innovations(f, DT, steady.sigma, steady.q, 200)
    assert float(np.mean(y * y) / S) == pytest.approx(1.0, abs=1e-6)   # in-sample NIS: 1 by construction
    g = f.copy()
    g[12_000:] += np.random.default_rng(5).standard_normal(8000) * SIGMA[0] * math.sqrt(1.5**2 - 1.0)
    changed = fit_axis(g, DT)
    assert changed.nis_mean > 1.15 > changed.nis_band[1]
    assert not changed.consistent


def test_a_wrong_q_makes_the_innovations_coloured():
    f = ca_process(20_000, Q, SIGMA, seed=3)[:, 0]
    y, S = steady_innovations(f, DT, SIGMA[0], Q[0] / 1e3, burn_in=200)   # q 1000x too small: lagging filter
    frac, rho = whiteness(y, 50)
    assert frac > 0.5 and rho[0] > 0.3
    assert np.mean(y * y) / S > nis_band(y.size)[1]
    # and the likelihood prefers the true parameters
    assert innovation_nll(f, DT, SIGMA[0], Q[0], 200) < innovation_nll(f, DT, SIGMA[0], Q[0] / 1e3, 200)
    assert innovation_nll(f, DT, SIGMA[0], Q[0], 200) < innovation_nll(f, DT, 2 * SIGMA[0], Q[0], 200)


def test_steady_innovations_equal_the_streaming_filter_after_its_transient():
    """The LTI innovation recursion is the project's ForceKalman in steady state (independent code path)."""
    f = ca_process(3000, Q, SIGMA, seed=5)
    y, S = steady_innovations(f[:, 0], DT, SIGMA[0], Q[0])
    kf = ForceKalman(DT, SIGMA, Q)
    kf.reset(np.array([f[0, 0], 0.0, 0.0]))
    prior = np.empty(3000)
    for k in range(1, 3000):
        kf.predict(DT)
        prior[k] = kf.value[0]
        kf.update(np.array([f[k, 0], 0.0, 0.0]))
    np.testing.assert_allclose(y[500:], (f[:, 0] - prior)[500:], atol=1e-6)


def test_contiguous_segments_from_sequence_numbers_and_from_times():
    t = np.array([0.0, 0.011, 0.019, 0.051, 0.059, 0.070])       # arrival jitter, three samples not recorded
    dt, runs = contiguous_segments(t, np.array([0, 1, 2, 5, 6, 7]))
    assert [r.tolist() for r in runs] == [[0, 1, 2], [3, 4, 5]]
    assert dt == pytest.approx((0.019 + 0.019) / 4)               # the stretches' duration over their steps
    dt, runs = contiguous_segments(np.array([0.0, 0.01, 0.02, 0.05, 0.06, 0.06, 0.07]))  # a gap, a repeat
    assert [r.tolist() for r in runs] == [[0, 1, 2], [3, 4], [5, 6]]
    assert dt == pytest.approx(0.01)


# -- the channels --------------------------------------------------------------------------------
def test_cli_writes_the_tuned_values_as_loadable_config(synthetic_log, tmp_path, capsys):
    out = tmp_path / "tuned.toml"
    rc, stdout, _ = run(["tune", "kalman", str(synthetic_log), "--out", str(out)], capsys)
    assert rc == 0
    cfg = load_config(out)
    np.testing.assert_allclose(cfg.filter.wrist_force.measurement_std, SIGMA, rtol=0.10)
    np.testing.assert_allclose(cfg.filter.wrist_force.jerk_psd, Q, rtol=0.10)
    assert "NIS" in stdout and "hand force, N" in stdout
    assert "t = 10.00-609.99 s of log time" in stdout


def test_wrist_torque_channel_fits_the_torque_columns(synthetic_log, tmp_path, capsys):
    """Force noise 0.09-0.33 N, torque noise 0.015-0.025 N·m in the same log: the torque channel gets the
    torques' σ and q, under [filter.wrist_torque], and the force section is left alone."""
    out = tmp_path / "torque.toml"
    rc, stdout, _ = run(["tune", "kalman", str(synthetic_log), "--channel", "wrist_torque", "--out", str(out)],
                        capsys)
    assert rc == 0 and "hand torque, N·m" in stdout
    text = out.read_text()
    assert "[filter.wrist_torque]" in text and "[filter.wrist_force]" not in text
    cfg = load_config(out)
    np.testing.assert_allclose(cfg.filter.wrist_torque.measurement_std, TORQUE_SIGMA, rtol=0.10)
    np.testing.assert_allclose(cfg.filter.wrist_torque.jerk_psd, TORQUE_Q, rtol=0.10)
    assert cfg.filter.wrist_force == load_config(None).filter.wrist_force


def test_raw_wrist_topic_is_rotated_to_the_base_frame(run_log):
    """/wrist/raw in the sensor frame, base_R_sensor = Rz(-pi/2) (SPEC §3.2): base x = sensor y, base
    y = -sensor x. The sensor's σ (0.2, 0.4, 0.1) N and (0.01, 0.03, 0.02) N·m become (0.4, 0.2, 0.1) N and
    (0.03, 0.01, 0.02) N·m in the base frame; the constant bias does not matter."""
    for channel, base_sigma in (("wrist_force", (0.4, 0.2, 0.1)), ("wrist_torque", (0.03, 0.01, 0.02))):
        d = channel_from_log(run_log, channel)
        assert d.topic == "/wrist/raw" and d.seq is not None
        assert any("frames.wrist_zyx_rad" in n for n in d.notes)
        fits = tune_kalman(d.t, d.values, seq=d.seq)
        assert fits[0].dt == pytest.approx(DT, rel=1e-3)   # the sensor's period, not the jittered arrivals
        np.testing.assert_allclose([f.sigma for f in fits], base_sigma, rtol=0.10)


def test_probe_channel_fits_probe_raw_in_the_base_frame(tmp_path, capsys):
    """/probe/raw's ``force_sensor`` (what the Recorder writes for the probe) at 50 Hz, base_R_sensor =
    Rz(pi/2) Ry(-pi/2) (SPEC §3.2): base = (-sensor y, -sensor z, sensor x), so the sensor's σ
    (0.03, 0.05, 0.08) N read (0.05, 0.08, 0.03) N in the base frame."""
    dt = 0.02
    f = ca_process(15_000, np.array([300.0, 300.0, 300.0]), np.array([0.03, 0.05, 0.08]), seed=9, dt=dt)
    path = tmp_path / "probe.mcap"
    with Recorder(path, metadata={"world": "twin"}) as rec:
        for k in range(f.shape[0]):
            rec.probe_raw(ProbeSample(0.005 + k * dt, k, f[k]))
    out = tmp_path / "probe.toml"
    rc, stdout, _ = run(["tune", "kalman", str(path), "--topic", "/probe/raw", "--channel", "probe_force",
                         "--out", str(out)], capsys)
    assert rc == 0 and "samples of /probe/raw at 50.0 Hz" in stdout
    cfg = load_config(out)
    np.testing.assert_allclose(cfg.filter.probe_force.measurement_std, (0.05, 0.08, 0.03), rtol=0.10)
    np.testing.assert_allclose(cfg.filter.probe_force.jerk_psd, (300.0, 300.0, 300.0), rtol=0.35)
    assert channel_from_log(path, "probe_force").topic == "/probe/raw"   # the channel's default topic


def test_load_cell_probe_fits_its_one_axis(tmp_path, capsys):
    """A 1-axis load cell (metadata probe = loadcell:...) reads (0, 0, F) along its z, mounted Ry(pi): base
    z. Only z is fitted; x and y keep the configuration's 0.05 N."""
    rng = np.random.default_rng(12)
    path = tmp_path / "cell.mcap"
    with Recorder(path, metadata={"world": "hardware", "probe": "loadcell:/dev/ttyACM0"}) as rec:
        for k in range(2000):
            rec.probe_raw(ProbeSample(100.0 + k * 0.02, k, np.array([0.0, 0.0, 0.4 + 0.12 * rng.standard_normal()])))
    out = tmp_path / "cell.toml"
    rc, stdout, _ = run(["tune", "kalman", str(path), "--channel", "probe_force", "--out", str(out)], capsys)
    assert rc == 0 and "base z only" in stdout
    std = load_config(out).filter.probe_force.measurement_std
    assert std[:2] == (0.05, 0.05) and std[2] == pytest.approx(0.12, rel=0.10)
    assert "x: not measured by this sensor" in out.read_text()


def test_missing_samples_are_gaps_not_neighbours(tmp_path, capsys):
    """/wrist/compensated skips a sample where two arrived in one cycle; the command's wrist_seq shows the
    gap. NaN readings are dropped the same way. The fit on the stretches still recovers σ and q."""
    n = 20_000
    f = ca_process(n, Q, SIGMA, seed=13)
    skip = set(range(150, n, 700))
    nan = {5000, 5001, 12345}
    path = tmp_path / "gaps.mcap"
    with Recorder(path) as rec:
        for k in range(n):
            if k in skip:
                continue
            t = 2.0 + k * DT
            row = [math.nan] * 6 if k in nan else [*f[k], 0.0, 0.0, 0.0]
            rec.write(TOPIC_WRIST_COMPENSATED, t, {"hand_wrench_base": row})
            rec.write(TOPIC_COMMAND, t, {"twist": [0.0] * 6, "wrist_seq": k})
    d = channel_from_log(path)
    assert d.seq is not None and d.seq.size == n - len(skip) - len(nan)
    assert any("dropped 3 NaN/inf samples" in note for note in d.notes)
    _, runs = contiguous_segments(d.t, d.seq)
    assert len(runs) == len(skip) + 2 + 1                   # each skip and each NaN run cuts a stretch
    fits = tune_kalman(d.t, d.values, seq=d.seq)
    assert fits[0].segments == len(runs) - 2                 # 0-149 and 5002-5049: shorter than the burn-in
    for fit, s, q in zip(fits, SIGMA, Q, strict=True):
        assert fit.sigma == pytest.approx(s, rel=0.10)
        assert fit.q == pytest.approx(q, rel=0.25)              # 20 000 samples: ~8 % standard error
    rc, stdout, _ = run(["tune", "kalman", str(path)], capsys)
    assert rc == 0 and "note: dropped 3 NaN/inf samples" in stdout and "contiguous stretches" in stdout


def test_the_help_names_every_channel_and_the_log_clock(capsys):
    assert list(CHANNEL_HELP) == list(CHANNELS)
    with pytest.raises(SystemExit):
        main(["tune", "kalman", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "monotonic clock" in text and "simulation time" in text and "--window-rel" in text
    assert "columns 3-5 of the wrist wrench" in text


# -- a run log's clock ---------------------------------------------------------------------------
def test_a_window_outside_a_run_log_names_its_time_range(run_log, capsys):
    rc, stdout, err = run(["tune", "kalman", str(run_log), "--window", "0", "1"], capsys)
    assert rc == 2 and stdout == "" and "Traceback" not in err
    assert "--window 0 1 holds no samples of /wrist/raw" in err
    assert "/wrist/raw spans 21510.20-21540.80 s of log time" in err
    assert "from the log's start at 21509.70 s" in err                 # the first event
    assert "PC's monotonic clock for run logs" in err and "--window-rel" in err


def test_window_rel_is_seconds_from_the_log_start(run_log, capsys):
    rc, rel, _ = run(["tune", "kalman", str(run_log), "--window-rel", "5.5", "25.5"], capsys)
    assert rc == 0
    assert "window 21515.20-21535.20 s of log time (5.50-25.50 s from the log's start)" in rel
    rc, ab, _ = run(["tune", "kalman", str(run_log), "--window", "21515.2", "21535.2"], capsys)
    assert rc == 0
    table = lambda s: s[s.index("axis"):]  # noqa: E731 - the fitted values: the same samples, the same fit
    assert table(rel) == table(ab)
    with pytest.raises(SystemExit) as exc:   # argparse: one or the other
        main(["tune", "kalman", str(run_log), "--window", "0", "1", "--window-rel", "0", "1"])
    assert exc.value.code == 2


# -- bad input: a clear message, exit code 2, no traceback ---------------------------------------
def _bad(argv: list[str], capsys, *expected: str) -> None:
    rc, stdout, err = run(argv, capsys)
    assert rc == 2, err
    assert stdout == "" and "Traceback" not in err and err.startswith("powersteer tune kalman: ")
    for text in expected:
        assert text in err, err


def test_bad_logs_are_clear_errors(tmp_path, run_log, synthetic_log, capsys):
    _bad(["tune", "kalman", str(tmp_path / "missing.mcap")], capsys, "no such log file")
    (tmp_path / "empty.mcap").write_bytes(b"")
    _bad(["tune", "kalman", str(tmp_path / "empty.mcap")], capsys, "is not an MCAP file or is empty",
         "give an MCAP log written by powersteer sim or run")
    with Recorder(tmp_path / "nothing.mcap"):
        pass
    _bad(["tune", "kalman", str(tmp_path / "nothing.mcap")], capsys, "the log holds no messages")
    with Recorder(tmp_path / "probe_only.mcap") as rec:
        for k in range(10):
            rec.probe_raw(ProbeSample(k * 0.02, k, np.zeros(3)))
    _bad(["tune", "kalman", str(tmp_path / "probe_only.mcap")], capsys,
         "no samples on /wrist/compensated or /wrist/raw, the wrist_force channel's input",
         "the log has: /probe/raw (10)", "use --channel probe_force")
    _bad(["tune", "kalman", str(run_log), "--channel", "probe_force"], capsys,
         "no samples on /probe/raw", "the run's probe sensor: none")
    _bad(["tune", "kalman", str(tmp_path / "probe_only.mcap"), "--topic", "/probe/raw"], capsys,
         "/probe/raw holds the probe force (probe_force), not the hand force; use --channel probe_force")
    _bad(["tune", "kalman", str(run_log), "--topic", "/wrist/raw", "--channel", "probe_force"], capsys,
         "use --channel wrist_force")
    _bad(["tune", "kalman", str(run_log), "--topic", "/no/such"], capsys,
         "no messages on /no/such; the log has: /events (1), /wrist/raw (3061)")
    _bad(["tune", "kalman", str(run_log), "--topic", "/control/command"], capsys,
         "/control/command holds the controller's filtered output, not a filter's input")
    _bad(["tune", "kalman", str(run_log), "--window", "5", "1"], capsys, "give two finite times T0 < T1")
    _bad(["tune", "kalman", str(run_log), "--window", "nan", "1"], capsys, "give two finite times T0 < T1")
    _bad(["tune", "kalman", str(run_log), "--window", "21515.25", "21517.25"], capsys,
         "200 samples are too few: the fit needs at least 600 consecutive samples",
         "6.0 s at 100 Hz", "widen the time window")
    _bad(["tune", "kalman", str(synthetic_log), "--out", str(tmp_path / "no" / "dir.toml")], capsys,
         "does not exist; create it first")


def test_bad_data_is_a_clear_error(tmp_path, capsys):
    with Recorder(tmp_path / "nan.mcap") as rec:
        for k in range(1000):
            rec.wrist_raw(WrenchSample(k * DT, k, np.full(6, np.nan)))
    _bad(["tune", "kalman", str(tmp_path / "nan.mcap")], capsys,
         "every sample of /wrist/raw in the data is NaN/inf", "check the sensor")
    with Recorder(tmp_path / "dead.mcap") as rec:
        for k in range(1000):
            rec.wrist_raw(WrenchSample(k * DT, k, np.array([0.3 * math.sin(k), 0.0, 0.2 * math.cos(k), 0, 0, 0])))
    _bad(["tune", "kalman", str(tmp_path / "dead.mcap")], capsys, "axis x: the signal is constant")
    with pytest.raises(ValueError, match="constant"):
        fit_axis(np.ones(1000), DT)
    with pytest.raises(ValueError, match="needs at least 600 consecutive samples"):
        fit_axis(np.random.default_rng(0).standard_normal(599), DT)
    with pytest.raises(ValueError, match="not uniform in time"):
        t = np.cumsum(np.where(np.arange(1000) % 2, 0.01, 0.015))
        tune_kalman(t, np.zeros((1000, 3)) + np.arange(1000)[:, None])
