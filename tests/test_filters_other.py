"""Butterworth, 1€, pass-through, the factory and the batch runner, against independent references."""

from __future__ import annotations

import numpy as np
import pytest
from OneEuroFilter import OneEuroFilter as RefOneEuro
from scipy import signal

from powersteer.core.filters import (
    CHANNELS,
    KINDS,
    ButterworthFilter,
    FilterParams,
    ForceKalman,
    OneEuro,
    PassThrough,
    make_filter,
    run_batch,
    white_noise_gain,
)

FS = 100.0


def noisy(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    return np.c_[np.sin(2 * np.pi * 1.3 * t), 4.0 * np.cos(2 * np.pi * 0.4 * t), 0.5 * t] + rng.normal(
        scale=0.3, size=(n, 3)
    )


# ------------------------------------------------------------------------------------ Butterworth
@pytest.mark.parametrize(("order", "cutoff"), [(5, 5.0), (2, 10.0), (3, 1.0)])
def test_streamed_butterworth_equals_sosfilt(order: int, cutoff: float) -> None:
    z = noisy(3000)
    f = ButterworthFilter(order, cutoff, FS)
    sos = signal.butter(order, cutoff, output="sos", fs=FS)
    ref = signal.sosfilt(sos, z, axis=0)
    out = np.empty_like(z)
    for k in range(len(z)):
        f.update(z[k])
        out[k] = f.value
        f.predict(0.002)  # predict holds
        np.testing.assert_array_equal(f.value, out[k])
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-12)
    # reset(z0): the steady state of a constant z0 (scipy's sosfilt_zi scaled by z0)
    z0 = z[0]
    f.reset(z0)
    zi = signal.sosfilt_zi(sos)[:, :, None] * z0[None, None, :]
    ref0, _ = signal.sosfilt(sos, z, axis=0, zi=zi)
    out0 = run_batch(f, z, np.arange(len(z)) / FS, reset=False)
    np.testing.assert_allclose(out0, ref0, rtol=0, atol=1e-12)


def test_butterworth_is_minus_3db_at_cutoff_and_unity_at_dc() -> None:
    f = ButterworthFilter(5, 5.0, FS)
    t = np.arange(4000) / FS
    z = np.c_[np.sin(2 * np.pi * 5.0 * t), np.full_like(t, 2.0), np.zeros_like(t)]
    out = run_batch(f, z, t)
    ts = t[2000:]  # steady state: fit a sin + b cos at 5 Hz, amplitude = |(a, b)|
    basis = np.c_[np.sin(2 * np.pi * 5.0 * ts), np.cos(2 * np.pi * 5.0 * ts)]
    ab = np.linalg.lstsq(basis, out[2000:, 0], rcond=None)[0]
    np.testing.assert_allclose(np.hypot(*ab), 1.0 / np.sqrt(2.0), rtol=1e-9)
    np.testing.assert_allclose(out[-1, 1], 2.0, rtol=1e-12)


def test_butterworth_rejects_cutoff_above_nyquist() -> None:
    with pytest.raises(ValueError, match="below half the sensor rate"):
        ButterworthFilter(5, 60.0, FS)


def test_white_noise_gain_is_impulse_energy() -> None:
    sos = signal.butter(5, 5.0, output="sos", fs=FS)
    imp = np.zeros(20000)
    imp[0] = 1.0
    h = signal.sosfilt(sos, imp)
    np.testing.assert_allclose(white_noise_gain(sos), np.sum(h**2), rtol=1e-9)


# ------------------------------------------------------------------------------------ 1€
@pytest.mark.parametrize(("mincut", "beta", "dcut", "sub"), [(1.0, 0.0, 1.0, 1), (0.5, 0.05, 1.0, 1),
                                                               (2.0, 0.3, 3.0, 3)])
def test_one_euro_equals_reference_package(mincut: float, beta: float, dcut: float, sub: int) -> None:
    rng = np.random.default_rng(4)
    n = 3000
    t = 1.0 + np.cumsum(rng.uniform(0.004, 0.03, size=n))  # irregular timestamps (t > 0: the reference
    # treats timestamp 0 as "no timestamp")
    z = np.c_[3 * np.sin(2 * np.pi * 0.8 * t), 10 * np.sign(np.sin(2 * np.pi * 0.3 * t)), t] + rng.normal(
        scale=0.3, size=(n, 3)
    )
    refs = [RefOneEuro(FS, mincutoff=mincut, beta=beta, dcutoff=dcut) for _ in range(3)]
    f = OneEuro(1.0 / FS, mincut, beta, dcut)
    for k in range(n):
        if k > 0:
            for _ in range(sub):  # sub-steps sum to the interval (the 1€ freq uses the real interval)
                f.predict((t[k] - t[k - 1]) / sub)
        f.update(z[k])
        expect = [refs[a](float(z[k, a]), float(t[k])) for a in range(3)]
        np.testing.assert_allclose(f.value, expect, rtol=0, atol=1e-12)
    if beta > 0:  # the adaptive cutoff really changed the output vs a fixed low-pass
        g = OneEuro(1.0 / FS, mincut, 0.0, dcut)
        h = run_batch(g, z, t)
        assert np.abs(h[-1] - f.value).max() > 1e-3


def test_one_euro_standstill_is_first_order_lowpass() -> None:
    """beta = 0: x̂_k = α x_k + (1 − α) x̂_{k−1}, α = 1/(1 + fs/(2π fc)) (literature.md §2)."""
    fc = 2.0
    f = OneEuro(1.0 / FS, fc, 0.0, 1.0)
    z = noisy(500)
    out = run_batch(f, z, np.arange(500) / FS)
    a = 1.0 / (1.0 + FS / (2 * np.pi * fc))
    ref = signal.lfilter([a], [1.0, -(1.0 - a)], z[1:], axis=0, zi=((1 - a) * z[0])[None, :])[0]
    np.testing.assert_allclose(out[1:], ref, atol=1e-12)


# ------------------------------------------------------------------------------------ pass-through
def test_pass_through_returns_last_measurement() -> None:
    f = PassThrough(0.01)
    np.testing.assert_array_equal(f.value, np.zeros(3))
    z = np.array([1.0, -2.0, 3.5])
    f.update(z)
    f.predict(0.002)
    v = f.value
    np.testing.assert_array_equal(v, z)
    z[0] = 99.0  # the filter owns its copy
    v[1] = 99.0
    np.testing.assert_array_equal(f.value, [1.0, -2.0, 3.5])
    f.reset(np.array([4.0, 5.0, 6.0]))
    np.testing.assert_array_equal(f.value, [4.0, 5.0, 6.0])


# ------------------------------------------------------------------------------------ factory
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("channel", CHANNELS)
def test_every_kind_builds_from_default_config_and_has_unit_dc_gain(kind: str, channel: str) -> None:
    f = make_filter(FilterParams(kind=kind), channel, FS)
    assert f.kind == kind
    assert f.nominal_period_s == pytest.approx(1.0 / FS)
    c = np.array([3.0, -1.5, 0.7])
    t = np.arange(1000) / FS
    t_out = np.arange(0.0, t[-1], 0.002)
    out = run_batch(f, np.tile(c, (1000, 1)), t, t_out)
    np.testing.assert_allclose(out[-50:], np.tile(c, (50, 1)), atol=1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_rejects_bad_input(kind: str) -> None:
    f = make_filter(FilterParams(kind=kind), "wrist_force", FS)
    f.update(np.ones(3))
    for dt in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="dt must be a positive"):
            f.predict(dt)
    with pytest.raises(ValueError, match="must be finite"):
        f.update(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        f.update(np.zeros(6))
    with pytest.raises(ValueError, match="3-vector of numbers"):
        f.update("abc")


def test_factory_rejects_unknown_channel_and_bad_rate() -> None:
    with pytest.raises(ValueError, match="unknown filter channel"):
        make_filter(FilterParams(), "ankle", FS)
    for rate in (0.0, -5.0, float("nan")):
        with pytest.raises(ValueError, match="sensor_rate_hz"):
            make_filter(FilterParams(), "wrist_force", rate)
    with pytest.raises(ValueError, match="below half the sensor rate"):
        make_filter(FilterParams(kind="butterworth"), "probe_force", 8.0)  # 5 Hz cutoff, 4 Hz Nyquist


def test_factory_uses_the_channel_parameters() -> None:
    cfg = FilterParams(kind="kalman")
    for channel in CHANNELS:
        f = make_filter(cfg, channel, FS)
        ch = getattr(cfg, channel)
        np.testing.assert_array_equal(f.sigma, ch.measurement_std)
        np.testing.assert_array_equal(f.jerk_psd, ch.jerk_psd)
    seed = make_filter(FilterParams(kind="seed_kalman"), "wrist_force", FS)
    assert seed.derivative_r_scale == cfg.wrist_force.derivative_r_scale


def test_butter_kalman_is_butterworth_then_force_kalman() -> None:
    cfg = FilterParams(kind="butter_kalman")
    f = make_filter(cfg, "wrist_force", FS)
    bw = ButterworthFilter(cfg.butterworth.order, cfg.butterworth.cutoff_hz, FS)
    sigma = np.array(cfg.wrist_force.measurement_std) * np.sqrt(white_noise_gain(bw.sos))
    kf = ForceKalman(1.0 / FS, sigma, cfg.wrist_force.jerk_psd)
    z = noisy(800)
    t = np.arange(800) / FS
    t_out = np.arange(0.0, t[-1], 0.002)
    b = run_batch(bw, z, t)
    ref = run_batch(kf, b, t, t_out)
    np.testing.assert_allclose(run_batch(f, z, t, t_out), ref, rtol=0, atol=1e-12)


# ------------------------------------------------------------------------------------ batch runner
@pytest.mark.parametrize("kind", ["seed_kalman", "kalman", "one_euro"])
def test_run_batch_equals_hand_written_streaming_loop(kind: str) -> None:
    f = make_filter(FilterParams(kind=kind), "wrist_force", FS)
    g = make_filter(FilterParams(kind=kind), "wrist_force", FS)
    z = noisy(300)
    t = 0.5 + np.arange(0, 1500, 5) * 0.002  # the same grid, so sample and output times tie exactly
    t_out = np.r_[0.49, 0.5 + np.arange(0, 1500) * 0.002]
    out = run_batch(f, z, t, t_out)
    np.testing.assert_array_equal(out[0], np.zeros(3))  # before the first measurement: reset state
    # hand-written: 5 control cycles of 2 ms per sensor sample, update first
    g.reset()
    manual = []
    for k in range(300):
        if k > 0:
            g.predict(0.002)
        g.update(z[k])
        manual.append(g.value)
        for _ in range(4):
            g.predict(0.002)
            manual.append(g.value)
    np.testing.assert_allclose(out[1:], np.array(manual), rtol=0, atol=1e-9)


def test_run_batch_validates_its_input() -> None:
    f = PassThrough(0.01)
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        run_batch(f, np.zeros((5, 2)), np.arange(5.0))
    with pytest.raises(ValueError, match="strictly increasing"):
        run_batch(f, np.zeros((3, 3)), np.array([0.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="non-decreasing"):
        run_batch(f, np.zeros((3, 3)), np.arange(3.0), np.array([1.0, 0.5]))
