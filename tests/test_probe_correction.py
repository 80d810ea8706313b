"""Probe-force corrections: the network's maths and training, the hysteresis features, the least-squares
and recursive fits against known answers, saved files, the controller hook, the twin's day drift."""

import numpy as np
import pytest

from powersteer.config import Config, ConfigError, config_from_dict
from powersteer.core.controller import Controller
from powersteer.core.frames import rotvec_to_matrix
from powersteer.core.probe_correction import (
    HysteresisFeatures,
    LinearHysteresisCorrection,
    MisoNetworkCorrection,
    RecursiveLeastSquares,
    logistic,
)
from powersteer.core.types import ProbeSample
from powersteer.correction import network as netmod
from powersteer.correction.io import load_correction, save_correction
from powersteer.correction.linear import fit_linear, online, replay_online
from powersteer.twin.sensors import housing_of_day


def _random_net(h=5, seed=0):
    rng = np.random.default_rng(seed)
    return MisoNetworkCorrection(rng.normal(size=(3, h, 3)), rng.normal(size=(3, h)), rng.normal(size=(3, h)),
                                 rng.normal(size=3), [-5, -6, -7], [5, 6, 7], [-10, -11, -12], [10, 11, 12])


def test_network_output_is_the_explicit_formula():
    net = _random_net()
    y = np.array([1.5, -2.0, 3.0])
    xn = 2 * (y - net.x_min) / (net.x_max - net.x_min) - 1
    expect = []
    for a in range(3):
        hid = 1.0 / (1.0 + np.exp(-(net.w1[a] @ xn + net.b1[a])))
        yn = net.w2[a] @ hid + net.b2[a]
        expect.append(net.y_min[a] + (yn + 1) * (net.y_max[a] - net.y_min[a]) / 2)
    np.testing.assert_allclose(net(y), expect, rtol=1e-12)
    np.testing.assert_allclose(net.batch(y[None])[0], expect, rtol=1e-12)
    assert logistic(np.array([0.0, 800.0, -800.0])).tolist() == [0.5, 1.0, 0.0]


def test_network_jacobian_matches_finite_differences():
    rng = np.random.default_rng(1)
    h = 4
    theta = rng.normal(size=5 * h + 1)
    X = rng.uniform(-1, 1, size=(7, 3))
    J = netmod._jacobian(theta, X, h)
    eps = 1e-6
    for k in range(theta.size):
        d = np.zeros_like(theta)
        d[k] = eps
        fd = (netmod._forward(theta + d, X, h)[0] - netmod._forward(theta - d, X, h)[0]) / (2 * eps)
        np.testing.assert_allclose(J[:, k], fd, atol=1e-8)


def test_levenberg_marquardt_learns_a_smooth_map_and_stops_early():
    rng = np.random.default_rng(2)
    X = rng.uniform(-5, 5, size=(1500, 3))
    Y = np.column_stack([2 * np.tanh(X[:, 0] / 3) + 0.3 * X[:, 1], X[:, 1] - 0.2 * X[:, 2] ** 2 / 5,
                         np.sin(X[:, 2] / 3) * 4])
    cfg = Config().probe_correction.network.model_copy(update={"hidden": 8, "max_epochs": 60})
    fit = netmod.train_networks(X, Y + 0.01 * rng.standard_normal(Y.shape), cfg)
    te = fit.split["test"]
    err = fit.correction.batch(X[te]) - Y[te]
    assert np.sqrt(np.mean(err**2, axis=0)).max() < 0.05          # the map is learnt (targets span ±4)
    assert sorted(np.concatenate(list(fit.split.values())).tolist()) == list(range(1500))  # a partition
    assert len(fit.split["train"]) == 1050 and len(fit.split["validation"]) == 225
    assert all(1 <= e <= 60 for e in fit.epochs)


def test_play_operator_and_features_step_equals_batch():
    f = HysteresisFeatures(lags=2, play_widths_n=(1.0,), cubic=True)
    up = np.linspace(0, 3, 31)
    Y = np.column_stack([np.concatenate([up, up[::-1]]), np.zeros(62), np.ones(62)])
    B = f.batch(Y)
    f.reset()
    S = np.array([f.step(y) for y in Y])
    np.testing.assert_allclose(S, B, atol=0)
    play_x = B[:, -3]
    # rising: the play output trails the input by half the width; falling: it holds until the band is crossed
    assert play_x[30] == pytest.approx(3.0 - 0.5)
    assert play_x[31] == pytest.approx(2.5)            # reversal: unchanged
    assert play_x[-1] == pytest.approx(0.5)            # back at 0: trails by +0.5
    np.testing.assert_allclose(B[5, 4:7], Y[4])        # lag 1
    np.testing.assert_allclose(B[5, 7:10], Y[3])       # lag 2
    assert f.size == B.shape[1] == 1 + 9 + 3 + 3
    assert len(f.names()) == f.size


def test_least_squares_recovers_a_known_linear_hysteresis_map():
    cfg = Config().probe_correction.linear.model_copy(update={"lags": 3, "play_widths_n": (0.5,), "ridge": 0.0})
    rng = np.random.default_rng(3)
    Y = np.cumsum(rng.normal(scale=0.3, size=(2000, 3)), axis=0)
    feats = HysteresisFeatures(3, (0.5,), True)
    theta = rng.normal(size=(feats.size, 3))
    F = feats.batch(Y) @ theta
    fit = fit_linear(Y, F, cfg)
    np.testing.assert_allclose(fit.correction.batch(Y), F, atol=1e-7)
    np.testing.assert_allclose(fit.correction.theta * fit.correction.scale[:, None], theta, rtol=1e-6, atol=1e-6)


def test_rls_equals_batch_least_squares_and_tracks_a_change():
    rng = np.random.default_rng(4)
    n, p = 400, 5
    Phi = rng.normal(size=(n, p))
    th = rng.normal(size=(p, 2))
    y = Phi @ th + 0.1 * rng.normal(size=(n, 2))
    P0 = 1e6 * np.eye(p)
    rls = RecursiveLeastSquares(np.zeros((p, 2)), P0, 1.0)
    for k in range(n):
        rls.update(Phi[k], y[k])
    batch = np.linalg.solve(Phi.T @ Phi + np.eye(p) / 1e6, Phi.T @ y)   # the prior P0 is a ridge of 1/P0
    np.testing.assert_allclose(rls.theta, batch, atol=1e-8)
    # forgetting: the parameters move to a new truth; the covariance trace never exceeds its bound
    th2 = th + 1.0
    rls2 = RecursiveLeastSquares(batch, 0.01 * np.eye(p), 0.99)
    for _ in range(1500):
        phi = rng.normal(size=p)
        rls2.update(phi, phi @ th2)
        assert np.trace(rls2.P) <= rls2.max_trace * (1 + 1e-12)
    np.testing.assert_allclose(rls2.theta, th2, atol=1e-6)
    for _ in range(2000):   # no excitation: no wind-up
        rls2.update(np.zeros(p), np.zeros(2))
    assert np.trace(rls2.P) <= rls2.max_trace * (1 + 1e-12)


def test_online_replay_is_causal_and_adapts():
    cfg = Config().probe_correction.linear.model_copy(update={"lags": 1, "play_widths_n": (0.5,), "cubic": False})
    rng = np.random.default_rng(5)
    Y = np.cumsum(rng.normal(scale=0.3, size=(3000, 3)), axis=0)
    fit = fit_linear(Y, 1.5 * Y, cfg)
    oc = online(fit, cfg)
    out = replay_online(oc, Y, 2.0 * Y)        # the next day the gain is 2
    np.testing.assert_allclose(out[0], 1.5 * Y[0], atol=1e-3)   # first output: yesterday's fit (a-priori)
    np.testing.assert_allclose(out[-200:], 2.0 * Y[-200:], atol=0.02 * np.abs(Y).max())
    with pytest.raises(ValueError, match="reading first"):
        online(fit, cfg).observe([1.0, 2.0, 3.0])


def test_saved_corrections_round_trip_without_pickle(tmp_path):
    net = _random_net()
    p = save_correction(net, tmp_path / "net.npz", {"day": 0})
    with np.load(p, allow_pickle=False) as z:
        assert str(z["kind"]) == "network"
    y = np.array([0.3, -1.0, 2.0])
    np.testing.assert_array_equal(load_correction(p)(y), net(y))
    feats = HysteresisFeatures(2, (0.3, 0.8), True)
    lin = LinearHysteresisCorrection(feats, np.random.default_rng(6).normal(size=(feats.size, 3)), np.ones(feats.size))
    q = save_correction(lin, tmp_path / "lin.npz")
    Y = np.random.default_rng(7).normal(size=(20, 3))
    np.testing.assert_array_equal(load_correction(q).batch(Y), lin.batch(Y))
    with pytest.raises(ValueError, match="no such file"):
        load_correction(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(2))
    with pytest.raises(ValueError, match="not a probe-correction file"):
        load_correction(tmp_path / "other.npz")
    with pytest.raises(ValueError, match=".npz"):
        save_correction(net, tmp_path / "net.pkl")


def test_controller_applies_the_probe_correction_in_the_sensor_frame():
    cfg = Config()
    ctl = Controller(cfg.controller_params())
    ctl.set_bias(probe_offset=np.array([0.1, 0.2, 0.3]))
    R_tcp = rotvec_to_matrix(cfg.robot.home_tcp_pose[3:6])
    R = ctl.probe_mount.base_R_sensor(R_tcp)
    raw = np.array([2.1, -0.8, 1.3])
    ctl.process_probe(ProbeSample(t=0.0, seq=0, force_sensor=raw), R_tcp)
    np.testing.assert_allclose(ctl.last_probe_unfiltered_base, R @ (raw - [0.1, 0.2, 0.3]), atol=1e-12)
    G = np.array([[2.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 3.0]])
    seen = []
    ctl.probe_correction = lambda p: (seen.append(p.copy()), G @ p)[1]
    ctl.process_probe(ProbeSample(t=0.02, seq=1, force_sensor=raw), R_tcp)
    np.testing.assert_allclose(seen[0], raw - [0.1, 0.2, 0.3], atol=1e-12)          # zeroed, sensor frame
    np.testing.assert_allclose(ctl.last_probe_unfiltered_base, R @ G @ (raw - [0.1, 0.2, 0.3]), atol=1e-12)


def test_housing_days_are_deterministic_and_day_zero_is_the_configured_housing():
    cc = Config().twin.probe.compliant
    G0, play0, tau0, pre0 = housing_of_day(cc)
    np.testing.assert_array_equal(G0, np.asarray(cc.gain_matrix))
    assert tau0 == cc.creep_tau_s and not pre0.any()
    d1 = cc.model_copy(update={"day": 1})
    G1, play1, tau1, pre1 = housing_of_day(d1)
    G1b, *_ = housing_of_day(d1)
    np.testing.assert_array_equal(G1, G1b)
    assert 0.02 < np.abs(G1 - G0).mean() < 0.5 and np.all(play1 > 0) and tau1 > 0 and np.abs(pre1).max() > 0


def test_config_rejects_a_split_with_no_test_rows():
    with pytest.raises(ConfigError, match="test split"):
        config_from_dict({"probe_correction": {"network": {"train_fraction": 0.8, "validation_fraction": 0.2}}})
    with pytest.raises(ConfigError, match="min_force_n"):
        config_from_dict({"probe_correction": {"collect": {"min_force_n": 30.0, "max_force_n": 20.0}}})


def test_cli_collects_and_fits(tmp_path, capsys):
    from powersteer.cli import main

    pairs = tmp_path / "p.npz"
    assert main(["collect", "probe-pairs", "--sim", "--samples", "300", "--out", str(pairs)]) == 0
    corr = tmp_path / "c.npz"
    assert main(["probe-correction", "fit", "--pairs", str(pairs), "--out", str(corr)]) == 0
    out = capsys.readouterr().out
    assert "300 pairs" in out and "linear_hysteresis: test RMSE" in out
    c = load_correction(corr)
    assert c.kind == "linear_hysteresis"
    assert main(["collect", "probe-pairs", "--samples", "0", "--out", str(pairs)]) == 2
    assert main(["probe-correction", "fit", "--pairs", str(tmp_path / "none.npz")]) == 2


def test_propagated_noise_of_an_fir_correction_is_its_coefficient_norm():
    from powersteer.core.probe_correction import propagated_noise_std

    feats = HysteresisFeatures(lags=2, play_widths_n=(), cubic=False)   # [1, y, y[k-1], y[k-2]]
    theta = np.zeros((feats.size, 3))
    a = np.array([3.0, -2.0, 0.5])                                     # x: 3 y - 2 y[k-1] + 0.5 y[k-2]
    theta[1 + 0, 0], theta[4 + 0, 0], theta[7 + 0, 0] = a
    theta[1 + 1, 1] = 1.0                                             # y: identity
    theta[1 + 0, 2] = 2.0                                             # z: 2 x reading, no z input
    lin = LinearHysteresisCorrection(feats, theta, np.ones(feats.size))
    Y = np.cumsum(np.random.default_rng(8).normal(scale=0.2, size=(40000, 3)), axis=0)
    s = np.array([0.05, 0.1, 0.2])
    got = propagated_noise_std(lin.batch, Y, s, np.random.default_rng(9))
    expect = [0.05 * np.linalg.norm(a), 0.1, 2 * 0.05]
    np.testing.assert_allclose(got, expect, rtol=0.02)
    with pytest.raises(ValueError, match="sensor_noise_std_n"):
        propagated_noise_std(lin.batch, Y, [0.1, -1.0, 0.1], np.random.default_rng(0))


def _linear_fit_file(tmp_path, name="lin.npz"):
    cfg = Config().probe_correction.linear.model_copy(update={"lags": 2, "play_widths_n": (0.5,), "cubic": False})
    rng = np.random.default_rng(10)
    Y = np.cumsum(rng.normal(scale=0.3, size=(1500, 3)), axis=0)
    fit = fit_linear(Y, 1.5 * Y, cfg, sensor_noise_std_n=(0.05, 0.05, 0.05))
    return fit, save_correction(fit, tmp_path / name)


def test_attach_matches_the_probe_filter_to_the_corrections_noise_and_wraps_the_online_refit(tmp_path):
    from powersteer.core.probe_correction import OnlineProbeCorrection
    from powersteer.correction.io import attach_probe_correction, probe_filter_measurement_std

    fit, path = _linear_fit_file(tmp_path)
    noise = fit.correction.output_noise_std_n
    np.testing.assert_allclose(noise, 1.5 * 0.05, rtol=0.1)            # a gain of 1.5 passes 1.5 x the noise
    back = load_correction(path)
    np.testing.assert_array_equal(back.output_noise_std_n, noise)
    cfg = config_from_dict({"probe_correction": {"file": str(path)},
                            "filter": {"probe_force": {"measurement_std": [0.05, 0.2, 0.05]}}})
    assert probe_filter_measurement_std(cfg, back) == pytest.approx((max(noise), 0.2, max(noise)))
    ctl = Controller(cfg.controller_params())
    old_filter = ctl.probe_filter
    corr = attach_probe_correction(ctl, cfg)
    assert ctl.probe_correction is corr and ctl.probe_filter is not old_filter
    assert not hasattr(corr, "observe")                                # online re-fit off by default
    cfg.probe_correction.match_probe_filter = False
    assert probe_filter_measurement_std(cfg, back) == (0.05, 0.2, 0.05)
    cfg.probe_correction.online.enabled = True
    ctl = Controller(cfg.controller_params())
    oc = attach_probe_correction(ctl, cfg)
    assert isinstance(oc, OnlineProbeCorrection)
    np.testing.assert_array_equal(oc.theta, fit.correction.theta)
    # a file without the fit's covariance, or the static networks, cannot start a re-fit
    bare = save_correction(fit.correction, tmp_path / "bare.npz")
    cfg.probe_correction.file = str(bare)
    with pytest.raises(ValueError, match="inverse Gram"):
        attach_probe_correction(Controller(cfg.controller_params()), cfg)
    cfg.probe_correction.file = str(save_correction(_random_net(), tmp_path / "net.npz"))
    with pytest.raises(ValueError, match="networks"):
        attach_probe_correction(Controller(cfg.controller_params()), cfg)


class _Recorder:
    """A correction that doubles the reading and records what the controller gives it."""

    def __init__(self):
        self.observed, self.resets = [], 0

    def __call__(self, y):
        return 2.0 * np.asarray(y)

    def observe(self, ref):
        self.observed.append(np.asarray(ref).copy())

    def reset(self):
        self.resets += 1


def _feed(ctl, R_tcp, wrist_force_sensor, probe, n, t0=0.0):
    """``n`` control cycles at 50 Hz, a new wrist and probe sample in each (the controller's own update)."""
    from powersteer.core.types import RobotState, WrenchSample

    pose = np.asarray(ctl.cfg.robot.home_tcp_pose, float)
    seq0 = int(round(t0 * 1000))
    for k in range(n):
        t = t0 + 0.02 * k
        w = WrenchSample(t=t, seq=seq0 + k, wrench_sensor=np.r_[wrist_force_sensor, 0.0, 0.0, 0.0])
        p = ProbeSample(t=t, seq=seq0 + k, force_sensor=np.asarray(probe, float))
        ctl.update(t + 0.001, RobotState(t=t, tcp_pose=pose, tcp_twist=np.zeros(6)), w, p)


def test_controller_refits_from_the_wrist_only_while_the_hand_is_off_and_resets_on_rebias():
    cfg = config_from_dict({"gravity": {"mass_kg": 0.0}, "probe_correction": {"online": {"hands_off": "external"}}})
    R_tcp = rotvec_to_matrix(cfg.robot.home_tcp_pose[3:6])
    ctl = Controller(cfg.controller_params())
    rec = _Recorder()
    ctl.probe_correction = rec
    Rw = ctl.wrist_mount.base_R_sensor(R_tcp)
    Rp = ctl.probe_mount.base_R_sensor(R_tcp)
    f_base = np.array([0.5, -1.0, 8.0])                  # the patient's push on the probe, base frame
    wrist = Rw.T @ f_base                                # hands off: the wrist feels it alone
    probe = 0.5 * (Rp.T @ f_base)                        # the recorder doubles it back
    ctl.hands_off = False
    _feed(ctl, R_tcp, wrist, probe, 5)
    assert rec.observed == [] and ctl.probe_refit_steps == 0
    ctl.hands_off = True
    _feed(ctl, R_tcp, wrist, probe, 5, t0=1.0)
    # the first probe sample of the burst comes before its cycle's wrist sample: the wrist reading then is 1 s
    # old (stale), no reference
    assert len(rec.observed) == 4 == ctl.probe_refit_steps
    np.testing.assert_allclose(rec.observed[-1], Rp.T @ f_base, atol=1e-9)   # the reference, sensor frame
    np.testing.assert_allclose(ctl.last_probe_unfiltered_base, f_base, atol=1e-9)
    # a stale wrist sample is no reference
    n = len(rec.observed)
    ctl.process_probe(ProbeSample(t=5.0, seq=9999, force_sensor=probe), R_tcp)
    assert len(rec.observed) == n
    # agreement mode: the hand-force estimate (wrist - corrected probe) must be below the gate
    cfg2 = config_from_dict({"gravity": {"mass_kg": 0.0}})
    ctl2 = Controller(cfg2.controller_params())
    rec2 = _Recorder()
    ctl2.probe_correction = rec2
    _feed(ctl2, R_tcp, wrist, probe, 10)                 # agrees: re-fitted
    assert len(rec2.observed) >= 8
    k = len(rec2.observed)
    hand = np.array([0.0, 0.0, -5.0])                    # a hand pushing down 5 N
    _feed(ctl2, R_tcp, Rw.T @ (f_base + hand), probe, 30, t0=2.0)
    assert len(rec2.observed) - k <= 2                   # only until the hand filter has seen the push
    # a rebias resets the correction's reading history
    r0 = rec.resets
    ctl.start_rebias(samples=3)
    _feed(ctl, R_tcp, wrist, probe, 4, t0=10.0)
    assert ctl.last_rebias is not None and ctl.last_rebias.applied and rec.resets == r0 + 1
