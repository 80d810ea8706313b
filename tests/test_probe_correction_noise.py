"""The linear correction's noise handling (issue 7): the noise-penalised fit against its closed form and
its effect on collinear features, the recursive re-fit carrying the same penalty (exact against the
batch solution), the output hold band's step rule, files and the quick presses of the collection."""

import numpy as np
import pytest

from powersteer.config import Config
from powersteer.core.probe_correction import (
    HysteresisFeatures,
    LinearHysteresisCorrection,
    RecursiveLeastSquares,
    propagated_noise_std,
)
from powersteer.correction.data import press_sequence
from powersteer.correction.io import _load, save_correction
from powersteer.correction.linear import feature_noise, fit_linear, online

NOISE = (0.05, 0.05, 0.05)


def _hysteretic_stream(n=4000, seed=0):
    """A slow random walk of the true force, a play of 0.8 N on it (the housing's backlash), the sensor's
    white noise on the reading: the reading's play features are nearly collinear with the reading."""
    rng = np.random.default_rng(seed)
    f = np.cumsum(rng.normal(scale=0.08, size=(n, 3)), axis=0)
    p = np.empty_like(f)
    s = f[0].copy()
    for i in range(n):
        s = np.clip(s, f[i] - 0.4, f[i] + 0.4)
        p[i] = s
    y = 0.7 * p + np.asarray(NOISE) * rng.standard_normal(f.shape)
    return y, f


def test_noise_penalised_fit_is_the_closed_form_and_quietens_collinear_features():
    cfg = Config().probe_correction.linear.model_copy(update={"lags": 4, "noise_penalty": 8.0, "ridge": 0.0,
                                                             "output_hold_sigmas": 0.0})
    Y, F = _hysteretic_stream()
    fit = fit_linear(Y, F, cfg, sensor_noise_std_n=NOISE, rng=np.random.default_rng(1))
    c = fit.correction
    # closed form of min |Phi theta - F|^2 + kappa |dPhi theta|^2 with the same noise draws
    Phi = HysteresisFeatures(cfg.lags, cfg.play_widths_n, cfg.cubic).batch(Y) * c.scale
    dP = np.sqrt(8.0) * feature_noise(Y, cfg, c.scale, np.arange(len(Y)), NOISE, np.random.default_rng(1))
    theta = np.linalg.solve(Phi.T @ Phi + dP.T @ dP, Phi.T @ F)
    np.testing.assert_allclose(c.theta, theta, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(fit.penalty, dP.T @ dP / len(Y), rtol=1e-12)
    # against plain least squares: the output noise falls, the error on the clean force barely moves
    plain = fit_linear(Y, F, cfg.model_copy(update={"noise_penalty": 0.0}), sensor_noise_std_n=NOISE).correction
    assert plain.output_noise_std_n.max() > 1.5 * c.output_noise_std_n.max(), (plain.output_noise_std_n,
                                                                                 c.output_noise_std_n)
    rms = [np.sqrt(np.mean((m.batch(Y) - F) ** 2)) for m in (plain, c)]
    assert rms[1] < 1.25 * rms[0], rms
    # without the sensor's noise there is nothing to penalise: plain least squares
    assert fit_linear(Y, F, cfg).penalty is None


def test_rls_with_the_noise_penalty_equals_the_penalised_batch_solution():
    rng = np.random.default_rng(2)
    n, p, every = 600, 6, 50
    Phi = rng.normal(size=(n, p))
    y = Phi @ rng.normal(size=(p, 3)) + 0.1 * rng.normal(size=(n, 3))
    A = rng.normal(size=(p, 2))
    S = 0.3 * A @ A.T                      # rank 2, positive semi-definite
    p0 = 1e3
    rls = RecursiveLeastSquares(np.zeros((p, 3)), p0 * np.eye(p), 1.0, max_trace=1e9, penalty=S,
                                penalty_interval=every)
    for k in range(n):
        rls.update(Phi[k], y[k])
    # n steps carry n * S of penalty (12 blocks of 50 S); the prior P0 is a ridge of 1/p0
    batch = np.linalg.solve(Phi.T @ Phi + n * S + np.eye(p) / p0, Phi.T @ y)
    np.testing.assert_allclose(rls.theta, batch, rtol=1e-8, atol=1e-9)
    with pytest.raises(ValueError, match="semi-definite"):
        RecursiveLeastSquares(np.zeros((p, 3)), np.eye(p), 1.0, penalty=-np.eye(p))
    with pytest.raises(ValueError, match="penalty_interval"):
        RecursiveLeastSquares(np.zeros((p, 3)), np.eye(p), 1.0, penalty=S, penalty_interval=0)


def _identity_map(hold, snap=1.0, follow=0.0):
    feats = HysteresisFeatures(lags=0, play_widths_n=(), cubic=False)     # [1, y]
    theta = np.zeros((feats.size, 3))
    theta[1:4] = np.eye(3)
    return LinearHysteresisCorrection(feats, theta, np.ones(feats.size), output_hold_n=hold, output_snap=snap,
                                      output_follow=follow)


def test_output_hold_band_holds_creeps_and_jumps():
    h = np.array([0.5, 0.5, 0.5])
    c = _identity_map(h, follow=0.1)
    seq = [[0.0, 0, 0], [0.3, 0, 0], [0.3, 0, 0], [2.0, 0, 0], [1.9, 0, 0]]
    out = [c(y)[0] for y in seq]
    # first reading passes; 0.3 is inside the band: the output creeps 10 % of the way per reading;
    # 2.0 leaves the band: taken whole; 1.9 inside again: creeps
    expect = [0.0, 0.03, 0.03 + 0.1 * 0.27, 2.0, 2.0 - 0.01]
    np.testing.assert_allclose(out, expect, atol=1e-12)
    np.testing.assert_allclose(_identity_map(h, follow=0.1).batch(np.array(seq))[:, 0], expect, atol=1e-12)
    # snap = 2: between one and two half-widths the band's edge drags the output (a play operator)
    d = _identity_map(h, snap=2.0)
    np.testing.assert_allclose([d(y)[0] for y in ([0.0, 0, 0], [0.8, 0, 0], [2.0, 0, 0])], [0.0, 0.3, 2.0])
    # the fit the re-fit works on is the map itself, unaffected by the band
    np.testing.assert_allclose(c.linear(np.array(seq))[:, 0], [s[0] for s in seq])
    with pytest.raises(ValueError, match="output_follow"):
        _identity_map(h, follow=1.5)
    with pytest.raises(ValueError, match="output_hold_n"):
        _identity_map([0.5, -1.0, 0.5])


def test_hold_band_takes_out_a_held_forces_noise_and_keeps_its_mean():
    # a band of 6 sigma: no noise sample leaves it, the output is the first-order smoother alone, whose
    # white-noise gain is sqrt(a / (2 - a)) (a = 0.02: 0.1005)
    c = _identity_map(np.full(3, 6 * 0.2), follow=0.02)
    rng = np.random.default_rng(3)
    Y = 10.0 + 0.2 * rng.standard_normal((20000, 3))         # a held 10 N read with 0.2 N noise
    out = c.batch(Y)[500:]
    np.testing.assert_allclose(out.std(axis=0), 0.2 * np.sqrt(0.02 / 1.98), rtol=0.15)
    np.testing.assert_allclose(out.mean(axis=0), 10.0, atol=0.01)


def test_fitted_file_keeps_penalty_and_band_and_the_refit_uses_them(tmp_path):
    cfg = Config().probe_correction.linear.model_copy(update={"lags": 2})
    Y, F = _hysteretic_stream(1500, seed=4)
    fit = fit_linear(Y, F, cfg, sensor_noise_std_n=NOISE)
    c = fit.correction
    np.testing.assert_allclose(c.output_hold_n, cfg.output_hold_sigmas * c.output_noise_std_n)
    path = save_correction(fit, tmp_path / "c.npz")
    back, gram_inv, penalty = _load(path)
    np.testing.assert_array_equal(penalty, fit.penalty)
    np.testing.assert_array_equal(back.output_hold_n, c.output_hold_n)
    assert (back.output_snap, back.output_follow) == (cfg.output_snap, cfg.output_follow)
    np.testing.assert_allclose(back.batch(Y), c.batch(Y))
    oc = online(fit, cfg)
    assert oc.rls._U is not None and oc.rls.penalty_interval == cfg.penalty_interval
    np.testing.assert_allclose(oc.rls._U @ oc.rls._U.T, cfg.penalty_interval * fit.penalty, atol=1e-10)
    # the band is sized on the map's own noise: noise propagated through the map alone
    again = propagated_noise_std(c.linear, Y, NOISE, np.random.default_rng(0))
    np.testing.assert_allclose(again, c.output_noise_std_n, rtol=0.1)


def test_press_sequence_has_its_share_of_quick_presses():
    pc = Config().probe_correction.collect
    seq = press_sequence(pc, 3000.0, np.array([1.0, 0.0, 0.0]), np.random.default_rng(5))
    quick = (seq.rise >= pc.fast_rise_s[0]) & (seq.rise <= pc.fast_rise_s[1])
    assert seq.rise.min() >= pc.fast_rise_s[0]
    assert abs(quick.mean() - pc.fast_fraction) < 0.05, quick.mean()
    slow = pc.model_copy(update={"fast_fraction": 0.0})
    assert press_sequence(slow, 300.0, np.array([1.0, 0.0, 0.0]), np.random.default_rng(5)).rise.min() >= \
        pc.rise_s[0]


def test_sim_gives_the_controller_the_twins_grip_as_the_hands_off_signal(tmp_path, monkeypatch):
    """powersteer sim with the online re-fit on an external hands-off signal: the re-fit runs while the
    twin's hand is off the tool (the release scenario's coast) and only then."""
    import powersteer.correction.io as cio
    import powersteer.sim as sim
    from powersteer.config import config_from_dict

    Y, F = _hysteretic_stream(1500, seed=6)
    cfg0 = Config().probe_correction.linear.model_copy(update={"lags": 2})
    path = save_correction(fit_linear(Y, F, cfg0, sensor_noise_std_n=NOISE), tmp_path / "c.npz")
    seen = {}
    attach = cio.attach_probe_correction   # called by the run session's build_controller

    def spy(ctl, cfg):
        seen["ctl"] = ctl
        return attach(ctl, cfg)

    monkeypatch.setattr(cio, "attach_probe_correction", spy)
    cfg = config_from_dict({"bias": {"samples": 100}, "probe_correction": {
        "file": str(path), "linear": {"lags": 2}, "online": {"enabled": True, "hands_off": "external"}}})
    sim.run_sim(cfg, "release", out_dir=tmp_path / "run", plots=False, snapshot=False, record=False)
    ctl = seen["ctl"]
    p = cfg.twin.scenario
    rate = cfg.sensors.probe_rate_hz
    # hands off: the settle before the push and the coast after it (the held start before arming is rebias)
    hands_off_s = p.settle_s + p.release_coast_s
    assert 0.8 * hands_off_s * rate <= ctl.probe_refit_steps <= 1.2 * hands_off_s * rate + 5, ctl.probe_refit_steps
