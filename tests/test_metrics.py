"""Metrics on signals with known answers (closed forms or independent references)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, linalg, optimize
from scipy import signal as sps
from scipy.spatial.transform import Rotation

from powersteer.analysis import metrics as M
from powersteer.config import AnalysisConfig


def _smooth_random(rng, n_sines=12, f_lo=0.2, f_hi=3.0):
    """A band-limited random signal x(t) as a continuous function (sum of sines)."""
    f = rng.uniform(f_lo, f_hi, n_sines)
    a = rng.uniform(0.5, 2.0, n_sines)
    ph = rng.uniform(0, 2 * np.pi, n_sines)
    return lambda t: np.sum(
        a[:, None] * np.sin(2 * np.pi * f[:, None] * np.atleast_1d(t)[None, :] + ph[:, None]), axis=0
    )


# ------------------------------------------------------------------------------------------------
# static noise
# ------------------------------------------------------------------------------------------------
def test_static_noise_of_a_known_gaussian():
    rng = np.random.default_rng(0)
    sigma = np.array([0.3, 0.28, 0.08])
    mean = np.array([1.0, -2.0, 5.0])
    x = mean + rng.normal(size=(20000, 3)) * sigma
    st = M.static_noise(x)
    np.testing.assert_allclose(st.mean, mean, atol=0.01)
    np.testing.assert_allclose(st.std, sigma, rtol=0.02)
    # max of |N(0, σ)| over n = 20000 samples: the 1 − 1/(2n) quantile is ≈ 4.06 σ; allow 3.5-4.8 σ
    assert np.all(st.max_abs > 3.5 * sigma) and np.all(st.max_abs < 4.8 * sigma)
    # exact on a hand-made signal
    st2 = M.static_noise(np.array([1.0, 3.0, 2.0, 2.0]))
    assert st2.mean[0] == 2.0 and st2.max_abs[0] == 1.0


# ------------------------------------------------------------------------------------------------
# lag
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("fs", [100.0, 500.0])
@pytest.mark.parametrize("delay_s", [0.010, 0.013])
def test_pure_delay_is_measured_by_cross_correlation(fs, delay_s):
    rng = np.random.default_rng(int(fs) + int(delay_s * 1e4))
    x = _smooth_random(rng)
    t = np.arange(0, 20.0, 1 / fs)
    ref = x(t) + rng.normal(scale=0.1, size=t.size)
    sig = x(t - delay_s) + rng.normal(scale=0.1, size=t.size)
    lag = M.xcorr_lag(t, ref, t, sig, max_lag_s=0.5)
    assert lag == pytest.approx(delay_s, abs=0.001)
    assert M.xcorr_lag(t, sig, t, ref, max_lag_s=0.5) == pytest.approx(-delay_s, abs=0.001)


def test_lag_across_different_sampling_grids_and_vectors():
    """ref at 500 Hz, sig at 100 Hz with jittered arrival times; 3-axis force vectors."""
    rng = np.random.default_rng(3)
    xs = [_smooth_random(rng) for _ in range(3)]
    t_ref = np.arange(0, 15.0, 1 / 500)
    t_sig = np.arange(0, 15.0, 1 / 100) + rng.uniform(0, 2e-4, 1500)
    ref = np.column_stack([x(t_ref) for x in xs])
    sig = np.column_stack([x(t_sig - 0.010) for x in xs]) + rng.normal(scale=0.05, size=(t_sig.size, 3))
    assert M.xcorr_lag(t_ref, ref, t_sig, sig, max_lag_s=0.3) == pytest.approx(0.010, abs=0.001)


@pytest.mark.parametrize("delay_s", [0.004, 0.010, 0.020])
def test_lag_of_a_slow_ramped_circle_is_unbiased(delay_s):
    """A 0.5 Hz circle (the ``circles`` scenario) whose amplitude ramps up over 2 s and down over 2 s:
    an un-normalised correlation over a shrinking overlap reads such slow signals low (toward zero
    lag); the normalised one over a fixed reference window finds the delay."""
    t = np.arange(0.0, 14.0, 0.002)
    env = np.clip(np.minimum(t - 1.0, 13.0 - t) / 2.0, 0.0, 1.0)

    def circle(tt):
        e = np.interp(tt, t, env)
        return np.column_stack([e * np.cos(np.pi * tt), e * np.sin(np.pi * tt)]) * 10.0

    rng = np.random.default_rng(int(delay_s * 1e4))
    sig = circle(t - delay_s) + rng.normal(scale=0.05, size=(t.size, 2))
    assert M.xcorr_lag(t, circle(t), t, sig, max_lag_s=0.5) == pytest.approx(delay_s, abs=3e-4)


def test_lag_outside_search_range_is_nan():
    rng = np.random.default_rng(4)
    x = _smooth_random(rng)
    t = np.arange(0, 10, 0.01)
    assert math.isnan(M.xcorr_lag(t, x(t), t, x(t - 0.3), max_lag_s=0.1))


# ------------------------------------------------------------------------------------------------
# frequency response
# ------------------------------------------------------------------------------------------------
def test_butterworth_group_delay_matches_the_literature_and_the_measured_path():
    b, a = sps.butter(5, 5.0, fs=100.0)
    f = np.array([0.5, 1.0, 2.0, 4.0, 5.0])
    tf = M.frequency_response((b, a), f, 100.0)
    # literature.md §3.3 [DERIVED]: ≈ 102 ms at 0.1-1 Hz, 110 ms at 2 Hz, 161 ms at 5 Hz
    assert tf.group_delay_s[1] == pytest.approx(0.102, abs=0.003)
    assert tf.group_delay_s[2] == pytest.approx(0.110, abs=0.003)
    assert tf.group_delay_s[4] == pytest.approx(0.161, abs=0.003)
    assert tf.gain[4] == pytest.approx(1 / math.sqrt(2), abs=1e-6)  # −3 dB at the cutoff
    # the same filter as a black-box function, measured with sines, agrees
    fine = np.linspace(0.5, 5.0, 46)
    meas = M.frequency_response(lambda x: sps.lfilter(b, a, x), fine, 100.0)
    ref = M.frequency_response((b, a), fine, 100.0)
    np.testing.assert_allclose(meas.gain, ref.gain, atol=1e-3)
    np.testing.assert_allclose(meas.phase_rad, ref.phase_rad, atol=1e-3)
    np.testing.assert_allclose(meas.group_delay_s[1:-1], ref.group_delay_s[1:-1], atol=2e-3)


def _ca_kalman_steady(q, r, dt):
    """Steady-state constant-acceleration KF (white jerk, force measured only), built independently."""
    I3 = np.eye(1)
    A = np.block([[I3, dt * I3, dt**2 / 2 * I3], [0 * I3, I3, dt * I3], [0 * I3, 0 * I3, I3]])
    Q = q * np.array(
        [[dt**5 / 20, dt**4 / 8, dt**3 / 6], [dt**4 / 8, dt**3 / 3, dt**2 / 2], [dt**3 / 6, dt**2 / 2, dt]]
    )
    H = np.array([[1.0, 0.0, 0.0]])
    P = linalg.solve_discrete_are(A.T, H.T, Q, np.array([[r]]))
    K = P @ H.T / (H @ P @ H.T + r)
    return A, H, K


def test_ca_kalman_filter_has_a_gain_peak_above_one():
    dt, q, r = 0.01, 1e4, 0.1
    A, H, K = _ca_kalman_steady(q, r, dt)
    F = (np.eye(3) - K @ H) @ A

    def run(z):
        x = np.zeros(3)
        y = np.empty_like(z)
        for i, zi in enumerate(z):
            x = F @ x + K[:, 0] * zi
            y[i] = x[0]
        return y

    f = np.linspace(0.2, 10.0, 50)
    meas = M.frequency_response(run, f, 1 / dt, settle_s=1.0, periods=8)
    # closed form of the LTI filter x_k = F x_{k-1} + K z_k, y = H x: H (I − F e^{-jω})^{-1} K
    zinv = np.exp(-2j * np.pi * f * dt)
    exact = np.array([(H @ np.linalg.solve(np.eye(3) - F * zi, K))[0, 0] for zi in zinv])
    np.testing.assert_allclose(meas.gain, np.abs(exact), atol=2e-3)
    f_pk, g_pk = meas.peak()
    assert g_pk > 1.2
    i = int(np.argmax(np.abs(exact)))
    assert f_pk == pytest.approx(f[i], abs=0.25)
    # literature.md §3.3 table (q = 1e4: peak ≈ 1.43 at ≈ 2 Hz, discretisation of Q unstated); with the
    # exact white-jerk Q used here the peak is ≈ 1.49 at ≈ 2 Hz
    assert 1.35 < g_pk < 1.6
    assert f_pk == pytest.approx(2.0, abs=0.6)


def test_frequency_response_rejects_bad_frequencies():
    with pytest.raises(ValueError, match="freqs_hz"):
        M.frequency_response(([1.0], [1.0]), [0.0, 60.0], 100.0)


# ------------------------------------------------------------------------------------------------
# effort
# ------------------------------------------------------------------------------------------------
def test_force_required_for_speed_matches_the_literature_table():
    np.testing.assert_allclose(
        M.force_required_for_speed([0.02, 0.05, 0.10, 0.25], 0.0125, 0.95),
        [2.55, 4.95, 8.95, 20.95],
        atol=1e-12,
    )
    np.testing.assert_allclose(
        M.force_required_for_speed([0.02, 0.25], 0.0125, 0.25), [1.85, 20.25], atol=1e-12
    )


def test_apparent_damping_of_the_deadband_law():
    rng = np.random.default_rng(5)
    F = rng.uniform(0, 15, 2000)
    v = np.where(F > 0.95, 0.0125 * (F - 0.95), 0.0)
    B, F0 = M.apparent_damping(F, v, 0.005)
    assert B == pytest.approx(80.0, rel=1e-9) and F0 == pytest.approx(0.95, abs=1e-9)


def test_hand_force_stats_and_work_of_a_sine():
    t = np.linspace(0, 10, 100001)
    F0, w = 4.0, 2 * np.pi * 0.5
    f = np.column_stack([F0 * np.sin(w * t), np.zeros_like(t), np.zeros_like(t)])
    st = M.hand_force_stats(t, f)
    assert st.mean == pytest.approx(2 * F0 / np.pi, rel=1e-6)  # mean of |sin| = 2/π
    assert st.rms == pytest.approx(F0 / math.sqrt(2), rel=1e-6)
    assert st.peak == pytest.approx(F0, rel=1e-9)
    assert st.p95 == pytest.approx(F0 * math.sin(math.pi / 2 * 0.95), rel=1e-3)
    assert st.impulse == pytest.approx(10 * 2 * F0 / np.pi, rel=1e-6)
    v = 0.0125 * f  # a pure damper: v = F/80
    W, L = M.hand_work(t, f, v)
    assert W == pytest.approx(0.0125 * F0**2 / 2 * 10, rel=1e-6)  # ∫ α F0² sin² = α F0² T / 2
    assert L == pytest.approx(0.0125 * 2 * F0 / np.pi * 10, rel=1e-6)


# ------------------------------------------------------------------------------------------------
# coasting
# ------------------------------------------------------------------------------------------------
def test_first_order_release_coasts_v0_tau_and_stops_at_tau_ln():
    tau, v0, fs = 0.03, 0.05, 2000.0
    t = np.arange(-0.5, 20 * tau, 1 / fs)
    F = np.where(t < 0, 5.0, 0.0)  # hand lets go at t = 0
    v = np.where(t < 0, v0, v0 * np.exp(-np.clip(t, 0, None) / tau))
    vel = np.column_stack([v * 0.6, v * 0.8, np.zeros_like(v)])
    rel = M.release_times(t, np.column_stack([F, 0 * F, 0 * F]), release_n=1.0, grasp_n=2.0)
    assert rel.size == 1 and abs(rel[0]) <= 1 / fs
    c = M.coasting(t, vel, 0.0, stop_speed_mps=0.001)
    assert c.distance_m == pytest.approx(v0 * tau, rel=1e-4)
    assert c.stop_time_s == pytest.approx(tau * math.log(v0 / 0.001), rel=1e-4)
    assert c.distance_to_stop_m == pytest.approx(tau * (v0 - 0.001), rel=1e-4)


def test_deadband_law_behind_first_order_filter_matches_the_closed_form():
    """lit. §3.4: d_c = α τ [(F0 − η) − η ln(F0/η)]; F0 = 5 N, τ = 30 ms -> ≈ 0.9 mm."""
    alpha, eta, F0, tau = 0.0125, 0.95, 5.0, 0.03
    t = np.arange(0, 1.0, 1e-4)
    Ff = F0 * np.exp(-t / tau)
    v = np.where(Ff > eta, alpha * (Ff - eta), 0.0)
    c = M.coasting(t, v, 0.0, 0.001)
    expect = alpha * tau * ((F0 - eta) - eta * math.log(F0 / eta))
    assert c.distance_m == pytest.approx(expect, rel=1e-4)
    assert c.distance_m * 1e3 == pytest.approx(0.9, abs=0.05)


def test_hysteresis_counts_one_release_through_chatter():
    t = np.arange(0, 3, 0.01)
    F = np.where(t < 1.0, 5.0, 0.0)
    F[(t >= 1.0) & (t < 1.1)] = np.tile([0.9, 1.1], 5)  # chatter around the release threshold
    rel = M.release_times(t, F, release_n=1.0, grasp_n=2.0)
    assert rel.size == 1 and rel[0] == pytest.approx(0.99 + 0.01 * 4 / 4.1, abs=1e-9)


# ------------------------------------------------------------------------------------------------
# smoothness
# ------------------------------------------------------------------------------------------------
def _sparc_closed_form_half_sine(T, fc=10.0, th=0.05):
    """SPARC of s(t) = sin(π t / T) on [0, T] from its continuous Fourier magnitude
    V̂(f) = |cos(π f T)| / |1 − 4 f² T²| (V̂(0) = 1), as the arc length of that curve."""

    def vhat(f):
        f = np.asarray(f, dtype=float)
        den = 1 - 4 * f**2 * T**2
        with np.errstate(invalid="ignore", divide="ignore"):
            v = np.abs(np.cos(np.pi * f * T)) / np.abs(den)
        return np.where(np.abs(den) < 1e-12, np.pi / 4, v)

    grid = np.linspace(0, fc, 200001)
    above = np.flatnonzero(vhat(grid) >= th)
    i = above[-1]
    f_end = optimize.brentq(lambda f: vhat(f) - th, grid[i], grid[i + 1])
    # arc length ∫ sqrt((1/f_end)² + V̂'(f)²) df, split at the kinks (zeros of cos) of |cos|
    kinks = [(2 * k + 1) / (2 * T) for k in range(1, 100) if (2 * k + 1) / (2 * T) < f_end]
    edges = [0.0, *kinks, f_end]

    def integrand(f):
        h = 1e-7
        d = (vhat(f + h) - vhat(f - h)) / (2 * h)
        return math.sqrt((1 / f_end) ** 2 + float(d) ** 2)

    return -sum(
        integrate.quad(integrand, a, b, limit=200, epsabs=1e-10)[0]
        for a, b in zip(edges[:-1], edges[1:], strict=True)
    )


@pytest.mark.parametrize("T", [0.8, 1.5])
def test_sparc_of_a_half_sine_equals_its_closed_form(T):
    fs = 1000.0
    t = np.arange(0, T + 0.5 / fs, 1 / fs)
    s = np.sin(np.pi * t / T)
    ref = _sparc_closed_form_half_sine(T)
    got = M.sparc(t, s)
    assert got == pytest.approx(ref, rel=0.01)
    # smoother than the same movement with a superimposed tremor
    assert M.sparc(t, s * (1 + 0.3 * np.sin(2 * np.pi * 6 * t))) < got


def test_ldlj_of_a_minimum_jerk_profile_matches_its_closed_form():
    """x = D(10τ³ − 15τ⁴ + 6τ⁵): s_peak = 1.875 D/T, ∫(s'')² = 720 D²/T⁵ -> DJ = 720/1.875² = 204.8."""
    for D, T in ((0.2, 1.0), (0.05, 2.5)):
        t = np.linspace(0, T, 2001)
        tau = t / T
        s = D / T * (30 * tau**2 - 60 * tau**3 + 30 * tau**4)
        vel = np.column_stack([s, np.zeros_like(s), np.zeros_like(s)])
        assert M.ldlj(t, vel) == pytest.approx(-math.log(204.8), rel=2e-3)


# ------------------------------------------------------------------------------------------------
# tracking, contact, pose, drift
# ------------------------------------------------------------------------------------------------
def test_tracking_error_of_a_constant_offset_and_a_delay():
    t = np.linspace(0, 10, 10001)
    vc = np.column_stack([0.1 * np.sin(t), np.zeros_like(t), np.zeros_like(t)])
    vm = vc.copy()
    vm[:, 1] = 0.003
    rms, mx = M.tracking_error(t, vc, vm)
    assert rms == pytest.approx(0.003, rel=1e-9) and mx == pytest.approx(0.003, rel=1e-9)


def test_contact_force_stats_and_pose_jitter():
    t = np.linspace(0, 10, 100001)
    f = 8.0 + 0.1 * np.sin(2 * np.pi * 1.0 * t)
    mean, std, ptp = M.contact_force_stats(t, f, (2.0, 7.0))
    assert mean == pytest.approx(8.0, abs=1e-4)
    assert std == pytest.approx(0.1 / math.sqrt(2), rel=1e-3)
    assert ptp == pytest.approx(0.2, rel=1e-6)
    # pose: 20 µm amplitude circle and a 2 mrad wobble about z around a downward orientation
    pose = np.zeros((t.size, 6))
    pose[:, 0] = 0.1 + 20e-6 * np.cos(2 * np.pi * t)
    pose[:, 1] = 20e-6 * np.sin(2 * np.pi * t)
    rots = Rotation.from_rotvec([np.pi, 0, 0]) * Rotation.from_rotvec(
        np.column_stack([0 * t, 0 * t, 2e-3 * np.sin(2 * np.pi * 0.7 * t)])
    )
    pose[:, 3:] = rots.as_rotvec()
    j = M.pose_jitter(t, pose)
    assert j["position_rms_um"] == pytest.approx(20.0, rel=1e-3)
    assert j["position_max_um"] == pytest.approx(20.0, rel=1e-3)
    assert j["angle_max_mrad"] == pytest.approx(2.0, rel=1e-2)
    assert j["angle_rms_mrad"] == pytest.approx(2.0 / math.sqrt(2), rel=1e-2)


def test_a_known_bounce_counts_two_lift_offs():
    rng = np.random.default_rng(7)
    t = np.arange(0, 10, 0.002)
    f = np.full(t.size, 6.0)
    f[t < 1.0] = 0.0  # approach: not in contact yet
    f[(t > 3.0) & (t < 3.15)] = 0.0  # lift-off 1
    f[(t > 6.0) & (t < 6.2)] = 0.05  # lift-off 2
    f[(t > 8.0) & (t < 8.3)] = 0.6  # a dip, still in contact: not a lift-off
    f += rng.normal(scale=0.05, size=t.size)  # noise chatters around the 0.2 N threshold too
    f = np.abs(f)
    ev = M.lift_off_events(t, f, contact_n=1.0, lift_off_n=0.2)
    assert ev.size == 2
    np.testing.assert_allclose(ev, [3.0, 6.0], atol=0.01)
    assert M.lift_off_events(t, f, 1.0, 0.2, window=(4.0, 10.0)).size == 1


def test_hands_off_drift():
    t = np.linspace(0, 5, 501)
    pos = np.column_stack([0.1 + 0.002 * t / 5, np.full_like(t, -0.45), 0.35 - 0.0015 * t / 5])
    assert M.hands_off_drift(t, pos) == pytest.approx(0.0025, rel=1e-9)
    assert M.hands_off_drift(t, pos, (0.0, 2.5)) == pytest.approx(0.00125, rel=1e-9)


# ------------------------------------------------------------------------------------------------
# passivity
# ------------------------------------------------------------------------------------------------
def _white_force(n, rng):
    return rng.normal(scale=5.0, size=n)


def test_a_pure_damper_is_passive():
    rng = np.random.default_rng(11)
    fs, b = 500.0, 80.0
    t = np.arange(0, 60, 1 / fs)
    f = _white_force(t.size, rng)
    v = f / b + rng.normal(scale=1e-3, size=t.size)
    freqs, Y, coh = M.apparent_admittance(t, f, v, segment_s=2.0)
    band = (freqs > 0) & (freqs < 100)
    np.testing.assert_allclose(np.real(Y[band]), 1 / b, rtol=0.05)
    assert M.first_nonpassive_frequency(freqs, Y, coh, min_coherence=0.5) is None
    assert M.min_port_energy(t, f, f / b) >= 0.0


@pytest.mark.parametrize("delay_s", [0.05, 0.02])
def test_a_delayed_admittance_turns_active_at_quarter_period(delay_s):
    """Y = e^{−jωd}/b: Re Y = cos(ωd)/b < 0 first at ω = π/(2d), i.e. f = 1/(4d)."""
    rng = np.random.default_rng(12)
    fs, b = 500.0, 80.0
    t = np.arange(0, 60, 1 / fs)
    f = _white_force(t.size, rng)
    k = int(round(delay_s * fs))
    v = np.concatenate([np.zeros(k), f[:-k]]) / b
    freqs, Y, coh = M.apparent_admittance(t, f, v, segment_s=2.0)
    f_neg = M.first_nonpassive_frequency(freqs, Y, coh, min_coherence=0.5)
    expect = (np.pi / (2 * delay_s)) / (2 * np.pi)
    assert f_neg == pytest.approx(expect, rel=0.10)
    assert M.min_port_energy(t, f, v) < 0.0


# ------------------------------------------------------------------------------------------------
# bad input
# ------------------------------------------------------------------------------------------------
def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="strictly increasing"):
        M.hand_force_stats([0.0, 0.0, 1.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="one row per time sample"):
        M.hand_force_stats([0.0, 1.0, 2.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="too short"):
        M.xcorr_lag([0, 0.01, 0.02], [1, 2, 3], [0, 0.01, 0.02], [1, 2, 3], max_lag_s=0.5)
    with pytest.raises(ValueError, match="low < high"):
        M.hysteresis_state([1.0, 2.0], high=1.0, low=2.0)
    with pytest.raises(ValueError, match="release_force_n"):
        AnalysisConfig(release_force_n=3.0, grasp_force_n=2.0)


# ------------------------------------------------------------------------------------------------
# summarize: a synthetic run with known answers, through the recorder
# ------------------------------------------------------------------------------------------------
def _synthetic_run(path, segments=None, grip=None):
    from powersteer.core.types import Command, ProbeSample, Reason, RobotState, WrenchSample
    from powersteer.record import Recorder

    rng = np.random.default_rng(21)
    dt, T = 0.002, 8.0
    t = np.arange(0, T, dt)
    n = t.size
    tau, alpha, eta = 0.03, 0.0125, 0.95
    v0 = alpha * (5.0 - eta)
    F_true = np.zeros((n, 3))
    F_true[(t >= 2.0) & (t < 3.0), 0] = 5.0  # push along x, released at 3.0 s
    vx = np.where(t < 2.0, 0.0, np.where(t < 3.0, v0 * (1 - np.exp(-(t - 2.0) / tau)), 0.0))
    v_rel = v0 * (1 - math.exp(-1.0 / tau))
    vx = np.where(t >= 3.0, v_rel * np.exp(-(t - 3.0) / tau), vx)
    vy = np.where(t >= 3.5, 0.0005, 0.0)  # slow hands-off drift 0.5 mm/s
    twist = np.zeros((n, 6))
    twist[:, 0], twist[:, 1] = vx, vy
    pose = np.zeros((n, 6))
    pose[:, :3] = [0.1, -0.45, 0.35]
    pose[1:, 0] += np.cumsum(0.5 * (vx[1:] + vx[:-1]) * dt)
    pose[1:, 1] += np.cumsum(0.5 * (vy[1:] + vy[:-1]) * dt)
    pose[:, 3] = np.pi
    probe_true = np.zeros((n, 3))
    contact = t >= 5.0
    probe_true[contact, 2] = 5.0
    probe_true[((t >= 6.0) & (t < 6.1)) | ((t >= 7.0) & (t < 7.1)), 2] = 0.0  # two lift-offs
    probe_true[contact, 2] += rng.normal(scale=0.05, size=np.count_nonzero(contact))
    k = 5  # filtered = truth delayed 10 ms
    F_filt = np.vstack([np.zeros((k, 3)), F_true[:-k]]) + rng.normal(scale=0.1, size=(n, 3))
    raw_sigma = np.array([0.3, 0.1, 0.08])
    raw = np.zeros((n, 6))
    raw[:, :3] = np.array([0.5, -1.0, 4.7]) + rng.normal(size=(n, 3)) * raw_sigma
    reasons = [()] * n
    for i in np.flatnonzero(((t >= 2.5) & (t < 2.6)) | ((t >= 2.8) & (t < 2.9))):
        reasons[i] = (Reason.SPEED_CAP,)
    for i in np.flatnonzero(contact):
        reasons[i] = reasons[i] + (Reason.FIXTURE,)
    with Recorder(path, {"scenario": "synthetic"}) as rec:
        for i in range(n):
            rec.wrist_raw(WrenchSample(t[i], i, raw[i]))
            rec.probe_raw(ProbeSample(t[i], i, probe_true[i]))
            rec.robot_state(RobotState(t[i], pose[i], twist[i]))
            rec.command(
                t[i],
                Command(
                    twist[i],
                    reasons[i],
                    np.concatenate([F_filt[i], np.zeros(3)]),
                    probe_true[i],
                    fixture_active=bool(contact[i]),
                ),
            )
            extra = {} if segments is None else {"segment": str(segments[i])}
            if grip is not None:
                extra["grip"] = bool(grip[i])
            rec.truth(t[i], np.concatenate([F_true[i], np.zeros(3)]), probe_true[i], pose[i], **extra)
    return dict(t=t, raw=raw, F_filt=F_filt, v_rel=v_rel, tau=tau, vx=vx, probe=probe_true, pose=pose)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    from powersteer.record import read_log

    path = tmp_path_factory.mktemp("sum") / "run.mcap"
    d = _synthetic_run(path)
    return read_log(path), d


def test_summarize_a_synthetic_run_gives_its_known_answers(synthetic):
    log, d = synthetic
    s = M.summarize(log, "synthetic")
    assert s["scenario"] == "synthetic"
    assert s["hand_force_mean_n"] == pytest.approx(5.0 * 1.0 / 7.998, rel=0.01)
    assert s["hand_force_peak_n"] == pytest.approx(5.0, abs=1e-9)
    assert s["max_speed_mps"] == pytest.approx(d["vx"].max(), rel=1e-9)
    # until the stop: ∫ v e^{-t/τ} from 0 to τ ln(v/v_stop) = τ (v − v_stop)
    # (± one 2 ms sample of motion at v: the release instant is known to within a sample)
    assert s["coast_distance_mm"] == pytest.approx(
        d["tau"] * (d["v_rel"] - 0.001) * 1e3, abs=d["v_rel"] * 2e-3 * 1e3
    )
    assert s["stop_time_ms"] == pytest.approx(d["tau"] * math.log(d["v_rel"] / 0.001) * 1e3, rel=0.02)
    assert s["phase_lag_ms"] == pytest.approx(10.0, abs=1.0)
    assert s["lift_off_events"] == 2
    assert s["hands_off_drift_mm"] == pytest.approx(0.5 * (8.0 - 0.002 - 3.5), rel=0.01)
    assert s["safety_events"] == {}                      # the speed cap shapes, it is not an event
    assert s["limiter_cycles"] == {"speed_cap": 100}     # 2 x 0.1 s at 2 ms
    assert 4.0 < s["contact_force_mean_n"] < 5.0 and s["contact_force_std_n"] > 0.5  # bounces widen it
    # static noise: raw in the sensor frame has sigma (0.3, 0.1, 0.08); base = R_z(-pi/2) swaps x and y
    raw_b = s["static_noise_raw_max_abs_n"]
    assert (
        3.0 * 0.1 < raw_b[0] < 5.0 * 0.1
        and 3.0 * 0.3 < raw_b[1] < 5.0 * 0.3
        and 3 * 0.08 < raw_b[2] < 5 * 0.08
    )
    assert all(3.0 * 0.1 < x < 5.0 * 0.1 for x in s["static_noise_filtered_max_abs_n"])
    assert s["sparc"] is not None and s["sparc"] < 0 and s["ldlj"] is not None


def test_a_static_segment_labelled_by_the_twin_is_where_static_noise_is_measured(tmp_path):
    """The twin labels its segments (``/truth`` ``segment``): static noise is measured in the "static" one (the
    tour's first 2 s), not in the longest still, hands-off window elsewhere (after a release the tool rings)."""
    from powersteer.config import AnalysisConfig
    from powersteer.record import read_log

    t = np.arange(0, 8.0, 0.002)
    seg = np.where(t < 1.5, "static", "other")
    d = _synthetic_run(tmp_path / "run.mcap", segments=seg)
    s = M.summarize(read_log(tmp_path / "run.mcap"), "synthetic")
    settle = AnalysisConfig().window_settle_s
    m = (t >= settle) & (t <= t[t < 1.5][-1])
    raw = d["raw"][m, :3]
    expect = np.max(np.abs(raw - raw.mean(axis=0)), axis=0)[[1, 0, 2]]
    np.testing.assert_allclose(s["static_noise_raw_max_abs_n"], expect, rtol=1e-12)
    # unlabelled, the same log's longest still hands-off window is another one (from 3.5 s on)
    d2 = _synthetic_run(tmp_path / "plain.mcap")
    s2 = M.summarize(read_log(tmp_path / "plain.mcap"), "synthetic")
    assert s2["static_noise_raw_max_abs_n"] != s["static_noise_raw_max_abs_n"]
    assert np.array_equal(d2["raw"], d["raw"])


def test_summarize_with_explicit_windows(synthetic):
    log, d = synthetic
    t = d["t"]
    s = M.summarize(log, {"name": "synthetic", "static_s": (0.2, 1.8), "holds_s": [(5.3, 5.9)]})
    m = (t >= 0.2) & (t <= 1.8)
    raw = d["raw"][m, :3]
    expect = np.max(np.abs(raw - raw.mean(axis=0)), axis=0)[
        [1, 0, 2]
    ]  # base x = sensor y, base y = −sensor x
    np.testing.assert_allclose(s["static_noise_raw_max_abs_n"], expect, rtol=1e-12)
    f = d["F_filt"][m]
    np.testing.assert_allclose(
        s["static_noise_filtered_max_abs_n"], np.max(np.abs(f - f.mean(axis=0)), axis=0), rtol=1e-12
    )
    h = (t >= 5.3) & (t <= 5.9)
    fz = np.linalg.norm(d["probe"][h], axis=1)
    assert s["contact_force_mean_n"] == pytest.approx(fz.mean(), rel=1e-12)
    assert s["contact_force_std_n"] == pytest.approx(fz.std(ddof=1), rel=1e-12)
    assert s["lift_off_events"] == 0  # no bounce inside that hold


def test_summarize_of_a_log_without_truth_or_motion_gives_none():
    s = M.summarize({}, "empty")
    assert s["phase_lag_ms"] is None and s["coast_distance_mm"] is None and s["max_speed_mps"] is None


def test_segment_summary_gives_each_labelled_segment_its_known_answers(tmp_path):
    """The tour's per-segment view on the synthetic run labelled held / static / release / scan: each segment's
    figures are those of its own window (the same known answers as the whole-run summary), its limiter cycles
    are counted, and the bench's targets are judged where a segment is about one."""
    from powersteer.config import Config
    from powersteer.record import read_log

    t = np.arange(0, 8.0, 0.002)
    seg = np.select([t < 0.2, t < 1.5, t < 4.5], ["held", "static", "release"], "scan")
    d = _synthetic_run(tmp_path / "run.mcap", segments=seg)
    log = read_log(tmp_path / "run.mcap")
    rows = M.segment_summary(log, config=Config())
    assert [r["segment"] for r in rows] == ["static", "release", "scan"]        # "held" is skipped
    static, release, scan = rows
    assert (static["t0_s"], static["t1_s"]) == (pytest.approx(0.2), pytest.approx(t[t < 1.5][-1]))
    # static: raw / filtered max |noise| over the segment after the settle time, base frame x = sensor y
    settle = Config().analysis.window_settle_s
    m = (t >= 0.2 + settle) & (t < 1.5)
    raw = np.max(np.abs(d["raw"][m, :3] - d["raw"][m, :3].mean(axis=0)), axis=0)[[1, 0, 2]]
    filt = np.max(np.abs(d["F_filt"][m] - d["F_filt"][m].mean(axis=0)), axis=0)
    assert static["noise_reduction"] == pytest.approx(np.min(raw / filt), rel=1e-12)
    assert static["targets"]["noise_reduction"]["met"] is bool(np.min(raw / filt) >= 3.0)
    # release: the first-order coast of the whole-run test, and the speed at the release
    assert release["coast_distance_mm"] == pytest.approx(d["tau"] * (d["v_rel"] - 0.001) * 1e3,
                                                         abs=d["v_rel"] * 2e-3 * 1e3)
    assert release["release_speed_mps"] == pytest.approx(d["v_rel"], rel=0.07)   # ± one 2 ms sample of decay
    assert release["limiter_cycles"] == {"speed_cap": 100}                      # 2 x 0.1 s at 2 ms
    assert "targets" not in release                                             # a 5 N-release target only
    # scan: the two lift-offs miss the target of none
    assert scan["lift_off_events"] == 2 and scan["limiter_cycles"] == {}
    assert scan["targets"] == {"lift_off_events": {"target": "<= 0", "met": False}}
    # the whole-run summary counts the same limiter cycles and gives the release speed
    s = M.summarize(log, "synthetic")
    assert s["limiter_cycles"] == {"speed_cap": 100}
    assert s["release_speed_mps"] == pytest.approx(release["release_speed_mps"], rel=1e-12)
    # unlabelled runs have no segments
    assert M.segment_summary({k: v for k, v in log.items() if k != "/truth"}) == []


def test_release_and_drift_follow_the_twins_grip_where_it_is_recorded(tmp_path):
    """With the twin's grip flag in /truth, the release is the hand letting go of the tool (5.0 s here), not the
    hand force falling below analysis.release_force_n (3.0 s: the hand still holds the tool, and the robot's
    0.5 mm/s from 3.5 s on is the hand's doing): drift counts from then, and the coast after it is that of a
    robot already below the stop speed (0); every other figure is the same as without the flag."""
    from powersteer.config import AnalysisConfig
    from powersteer.record import read_log

    t = np.arange(0, 8.0, 0.002)
    _synthetic_run(tmp_path / "grip.mcap", grip=t < 5.0)
    _synthetic_run(tmp_path / "plain.mcap")
    s = M.summarize(read_log(tmp_path / "grip.mcap"), "synthetic")
    s0 = M.summarize(read_log(tmp_path / "plain.mcap"), "synthetic")
    settle = AnalysisConfig().window_settle_s
    assert s["hands_off_drift_mm"] == pytest.approx(0.5 * (8.0 - 0.002 - (5.0 + settle)), rel=0.01)
    assert s0["hands_off_drift_mm"] == pytest.approx(0.5 * (8.0 - 0.002 - 3.5), rel=0.01)
    assert s["coast_distance_mm"] == 0.0 and s["stop_time_ms"] == 0.0
    assert s["release_speed_mps"] == pytest.approx(0.0005, rel=1e-9)
    assert s0["coast_distance_mm"] == pytest.approx(1.51, abs=0.01)        # the force release's coast at 3.0 s
    changed = {"hands_off_drift_mm", "coast_distance_mm", "stop_time_ms", "release_speed_mps"}
    assert {k: v for k, v in s.items() if k not in changed} == {k: v for k, v in s0.items() if k not in changed}
