"""The force-scheduled low-pass with lead (core/filters/scheduled.py) against scipy and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from powersteer.config import Config
from powersteer.core.filters import ScheduledLead, make_filter

T = 0.01  # 100 Hz wrist sensor


def alpha(fc: float, dt: float = T) -> float:
    return 1.0 / (1.0 + 1.0 / (2.0 * math.pi * fc * dt))


def make(**kw) -> ScheduledLead:
    """The default wrist-force filter, with ``kw`` changed."""
    sc = Config().filter.scheduled
    args = dict(min_cutoff_hz=sc.min_cutoff_hz, max_cutoff_hz=sc.max_cutoff_hz, rate_cutoff_hz=sc.rate_cutoff_hz,
                schedule_cutoff_hz=sc.schedule_cutoff_hz, threshold=sc.wrist_force.threshold,
                span=sc.wrist_force.span, lead_s=sc.wrist_force.lead_s)
    args.update(kw)
    return ScheduledLead(T, **args)


def fixed(fc: float, lead: float = 0.0, rate_fc: float = 3.0) -> ScheduledLead:
    """A filter whose schedule never leaves its (single) cut-off."""
    return make(min_cutoff_hz=fc, max_cutoff_hz=fc, rate_cutoff_hz=rate_fc, threshold=0.0, lead_s=lead)


def stream(f: ScheduledLead, z: np.ndarray, z0: np.ndarray, substeps: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Reset to z0, then per sample: predict T in ``substeps`` steps, update; return (x̂ just after each update,
    the rate)."""
    f.reset(z0)
    xs, rs = [], []
    for zk in z:
        for _ in range(substeps):
            f.predict(T / substeps)
        f.update(zk)
        xs.append(list(f._xh))
        rs.append(list(f._rh))
    return np.array(xs), np.array(rs)


def test_fixed_cutoff_is_scipy_first_order_iir_and_its_rate():
    rng = np.random.default_rng(0)
    z = np.cumsum(rng.normal(size=(2000, 3)), axis=0) * 0.1 + rng.normal(size=(2000, 3))
    z0 = np.array([0.5, -0.2, 1.0])
    fc, rfc = 30.0, 3.0
    a, ar = alpha(fc), alpha(rfc)
    assert a > 0.5  # the 1/k floor is inactive from the second sample on: a pure first-order IIR
    x, r = stream(fixed(fc, rate_fc=rfc), z, z0, substeps=5)
    ref = signal.lfilter([a], [1.0, -(1.0 - a)], z, axis=0, zi=((1.0 - a) * z0)[None, :])[0]
    assert np.max(np.abs(x - ref)) < 1e-10
    d = np.diff(np.vstack([z0, ref]), axis=0) / T
    rref = signal.lfilter([ar], [1.0, -(1.0 - ar)], d, axis=0)
    assert np.max(np.abs(r - rref)) < 1e-8


def test_first_samples_after_a_reset_are_their_running_mean():
    rng = np.random.default_rng(1)
    z = rng.normal(scale=0.3, size=(200, 3)) + np.array([1.0, 2.0, 3.0])
    f = fixed(0.05)  # a = 0.0031: the 1/k floor holds for k < 319
    f.reset()
    for k in range(200):
        f.predict(T)
        f.update(z[k])
        np.testing.assert_allclose(f._xh, z[: k + 1].mean(axis=0), rtol=0, atol=1e-12)


@pytest.mark.parametrize("interpolate", [False, True])
def test_ramp_output_leads_by_the_lead_and_lags_by_the_iir_delay(interpolate):
    """For a ramp z = s t the EMA settles at s (t − T(1−a)/a) and the rate at s; between samples the output
    moves along the rate, so value(t) = s (t + lead − T(1−a)/a) at every control instant. With interpolation
    the line before and after an update coincide in the steady state: the same closed form holds."""
    fc, lead, s = 15.0, 0.025, np.array([2.0, -1.0, 0.5])
    a = alpha(fc)
    f = make(min_cutoff_hz=fc, max_cutoff_hz=fc, threshold=0.0, lead_s=lead, interpolate=interpolate)
    f.reset(np.zeros(3))
    t = 0.0
    for k in range(1, 400):
        for _ in range(5):  # a 500 Hz loop on a 100 Hz sensor
            f.predict(T / 5)
            t += T / 5
            if k > 300:
                np.testing.assert_allclose(f.value, s * (t + lead - T * (1 - a) / a), atol=1e-9)
        f.update(s * k * T)
    # (the sample taken at k T is applied at the same instant: no transport delay in this test)


def test_static_noise_is_reduced_as_the_rest_cutoff_predicts():
    rng = np.random.default_rng(2)
    sigma = np.array([0.33, 0.30, 0.09])
    z = rng.normal(size=(60000, 3)) * sigma
    f = make()
    assert (f.min_cutoff_hz, f.threshold) == (0.5, 0.6)
    f.reset()
    out = []
    for zk in z:
        f.predict(T)
        f.update(zk)
        out.append(f.value)
    out = np.array(out)[1000:]
    # first-order low-pass on white noise: var ratio a / (2 − a); the lead adds the rate's share
    a = alpha(0.5)
    pred = sigma * math.sqrt(a / (2.0 - a))
    got = out.std(axis=0)
    assert np.all(got > 0.95 * pred) and np.all(got < 1.15 * pred)
    # the schedule stays at rest: the smoothed copy's noise magnitude stays under the 0.6 N threshold although
    # |z| reaches ~1.5 N, so max |noise| drops by as much as σ
    assert np.max(np.linalg.norm(z, axis=1)) > 1.2
    assert np.all(np.max(np.abs(out), axis=0) < np.max(np.abs(z), axis=0) / 4)


def test_schedule_interpolates_on_the_larger_of_smoothed_measurement_and_estimate():
    f = make(threshold=1.5, span=1.0, lead_s=0.0)
    f.reset(np.zeros(3))
    assert f.cutoff_hz([0.0, 1.0, 0.0]) == 0.5
    assert f.cutoff_hz([0.0, 0.0, 2.0]) == pytest.approx(0.5 + 14.5 * 0.5)
    assert f.cutoff_hz([3.0, 4.0, 0.0]) == 15.0
    f.reset(np.array([0.0, 3.0, 0.0]))  # a release: the estimate is still large, the measurement zero
    assert f.cutoff_hz([0.0, 0.0, 0.0]) == 15.0


def test_schedule_reads_the_measurement_through_a_first_order_low_pass():
    """The schedule's input y is scipy's first-order IIR of z at schedule_cutoff_hz; each update's gain is
    a(fc(y)) with fc interpolated on max(|y|, |x̂|)."""
    rng = np.random.default_rng(4)
    z = np.column_stack([np.linspace(0.0, 3.0, 300), np.zeros(300), np.zeros(300)]) + rng.normal(
        scale=0.3, size=(300, 3))
    f = make(lead_s=0.0)
    ay = alpha(f.schedule_cutoff_hz)
    f.reset(np.zeros(3))
    y_ref = signal.lfilter([ay], [1.0, -(1.0 - ay)], z, axis=0)
    x = np.zeros(3)
    for k, zk in enumerate(z):
        m = max(np.linalg.norm(y_ref[k]), np.linalg.norm(x))
        w = min(1.0, max(0.0, (m - f.threshold) / f.span))
        a = max(alpha(f.min_cutoff_hz + (f.max_cutoff_hz - f.min_cutoff_hz) * w), 1.0 / (k + 2))
        x = x + a * (zk - x)
        f.predict(T)
        f.update(zk)
        np.testing.assert_allclose(f._yh, y_ref[k], atol=1e-12)
        np.testing.assert_allclose(f._xh, x, atol=1e-12)


def test_release_is_tracked_at_full_speed():
    """A 5 N push released to 0: the estimate drops below the law's 0.95 N deadband within the time the
    15 Hz low-pass needs, not the 0.5 Hz rest cut-off's (which would take ~0.5 s)."""
    f = make(lead_s=0.0)
    f.reset(np.array([5.0, 0.0, 0.0]))
    n = 0
    while f.value[0] > 0.95:
        f.predict(T)
        f.update(np.zeros(3))
        n += 1
    a = alpha(15.0)
    # above threshold + span the decay is (1 − a)^k; below it the cut-off falls, so a few samples more
    k_full = math.ceil(math.log(1.6 / 5.0) / math.log(1.0 - a))
    assert k_full <= n <= k_full + 6


def _noisy_circle(n: int, rng: np.random.Generator) -> np.ndarray:
    k = np.arange(n)[:, None]
    return 5.0 * np.hstack([np.sin(2 * np.pi * 0.5 * k * T), np.cos(2 * np.pi * 0.5 * k * T), 0 * k]) \
        + rng.normal(scale=0.3, size=(n, 3))


def test_interpolation_is_the_first_order_hold_of_the_corrections():
    """Same estimate and rate as without interpolation; the output is continuous at every update, and between
    updates it is the uninterpolated output plus the step c faded out linearly over the sensor period."""
    rng = np.random.default_rng(5)
    z = _noisy_circle(1500, rng)
    plain, held = make(), make(interpolate=True)
    sub = 5                                   # a 500 Hz loop on the 100 Hz sensor
    plain.reset(z[0])
    held.reset(z[0])
    steps_plain, steps_held = [], []
    prev_p, prev_h = plain.value_list(), held.value_list()
    for zk in z[1:]:
        before = held.value_list()
        plain.update(zk)
        held.update(zk)
        assert held._xh == plain._xh and held._rh == plain._rh   # the estimate itself is untouched
        after = held.value_list()
        np.testing.assert_allclose(after, before, rtol=0, atol=1e-12)   # continuous at the update
        c = np.subtract(before, plain.value_list())
        for j in range(1, sub + 1):
            plain.predict(T / sub)
            held.predict(T / sub)
            w = max(0.0, 1.0 - j / sub)
            np.testing.assert_allclose(held.value_list(), np.add(plain.value_list(), c * w), rtol=0, atol=1e-12)
            vp, vh = plain.value_list(), held.value_list()
            steps_plain.append(np.linalg.norm(np.subtract(vp, prev_p)))
            steps_held.append(np.linalg.norm(np.subtract(vh, prev_h)))
            prev_p, prev_h = vp, vh
    # the staircase is gone: the largest cycle-to-cycle step is a fraction of the uninterpolated one
    # (a 100 Hz step of 0.485 x the noise spread over 5 cycles, plus the rate's share)
    p99_plain, p99_held = np.percentile(steps_plain, 99), np.percentile(steps_held, 99)
    assert p99_held < 0.4 * p99_plain, (p99_held, p99_plain)


def test_interpolation_after_a_reset_and_a_refused_sample():
    f = make(interpolate=True)
    f.reset(np.ones(3))
    f.predict(T)
    f.update(np.array([2.0, 1.0, 1.0]))
    assert f.value_list() == pytest.approx([1.0, 1.0, 1.0], abs=1e-12)   # continuous with the reset value
    f.reset(np.full(3, 4.0))                                              # a reset drops the pending step
    np.testing.assert_array_equal(f.value, np.full(3, 4.0))
    with pytest.raises(ValueError, match="finite"):
        f.update(np.array([math.nan, 0.0, 0.0]))
    np.testing.assert_array_equal(f.value, np.full(3, 4.0))


def test_factory_passes_the_interpolation_flag():
    cfg = Config()
    cfg.filter.kind = "scheduled"
    cfg.filter.scheduled.wrist_force.interpolate = True
    assert make_filter(cfg.filter, "wrist_force", 100.0).interpolate is True
    assert make_filter(cfg.filter, "wrist_torque", 100.0).interpolate is False


def test_factory_builds_each_channel_with_its_thresholds_and_lead():
    cfg = Config()
    cfg.filter.kind = "scheduled"
    sc = cfg.filter.scheduled
    for ch, rate in (("wrist_force", 100.0), ("wrist_torque", 100.0), ("probe_force", 50.0)):
        f = make_filter(cfg.filter, ch, rate)
        want = getattr(sc, ch)
        assert isinstance(f, ScheduledLead)
        assert (f.threshold, f.span, f.lead_s, f.nominal_period_s) == (want.threshold, want.span, want.lead_s,
                                                                      1.0 / rate)
        assert f.interpolate is want.interpolate is False   # off by default (config.py: the stiff-grip margin)
        assert (f.min_cutoff_hz, f.max_cutoff_hz, f.rate_cutoff_hz, f.schedule_cutoff_hz) == (
            sc.min_cutoff_hz, sc.max_cutoff_hz, sc.rate_cutoff_hz, sc.schedule_cutoff_hz)


@pytest.mark.parametrize("kw, match", [
    ({"min_cutoff_hz": 0.0}, "min_cutoff_hz"),
    ({"max_cutoff_hz": 0.1}, "max_cutoff_hz"),
    ({"span": -1.0}, "span"),
    ({"lead_s": math.nan}, "lead_s"),
    ({"threshold": -0.5}, "threshold"),
    ({"schedule_cutoff_hz": math.inf}, "schedule_cutoff_hz"),
])
def test_bad_parameters_name_themselves(kw, match):
    with pytest.raises(ValueError, match=match):
        make(**kw)


def test_nan_measurement_is_refused_and_state_kept():
    f = fixed(10.0)
    f.reset(np.ones(3))
    with pytest.raises(ValueError, match="finite"):
        f.update(np.array([1.0, math.nan, 0.0]))
    np.testing.assert_array_equal(f.value, np.ones(3))
