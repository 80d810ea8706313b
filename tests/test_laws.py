"""Admittance laws: known answers (SPEC §3.6 eq. 10), properties, and independent references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import expit

from powersteer.core import registry
from powersteer.core.laws import DeadbandLaw, LawParams, MassDamperLaw, SigmoidLaw, make_law

DT = 0.002
forces = st.floats(-200.0, 200.0, allow_nan=False)
wrenches = st.lists(forces, min_size=6, max_size=6).map(np.array)

# linear: the seed's constants (SPEC §3.6); angular: the project's documented choice in the schema
_D = LawParams().deadband
ALPHA = np.array([0.0125, 0.0125, 0.0125, *_D.alpha_ang])
ETA = np.array([0.95, 0.95, 0.25, *_D.eta_torque_nm])


def ref_deadband(w: np.ndarray) -> np.ndarray:
    """SPEC eq. 10 vectorised, written independently of the implementation."""
    return np.where(np.abs(w) <= ETA, 0.0, np.sign(w) * ALPHA * (np.abs(w) - ETA))


def test_seed_constants_at_5_newton_on_x():
    law = make_law(LawParams())
    v = law(np.array([5.0, 0, 0, 0, 0, 0]), DT)
    assert v[0] == pytest.approx(0.0125 * (5.0 - 0.95), abs=1e-15)
    assert v[0] == pytest.approx(0.050625, abs=1e-15)
    assert np.all(v[1:] == 0.0)
    # z has the smaller seed threshold 0.25 N
    assert law([0, 0, -5.0, 0, 0, 0], DT)[2] == pytest.approx(-0.0125 * (5.0 - 0.25), abs=1e-15)


@given(wrenches)
def test_deadband_matches_reference(w):
    np.testing.assert_allclose(make_law(LawParams())(w, DT), ref_deadband(w), rtol=1e-13, atol=1e-15)


@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6))
def test_zero_inside_deadband(frac):
    w = np.array(frac) * ETA  # |F_i| <= eta_i on every axis, including the edges
    assert np.all(make_law(LawParams())(w, DT) == 0.0)


@given(wrenches, wrenches)
def test_deadband_lipschitz_continuous(w1, w2):
    """|v(F1) - v(F2)| <= alpha |F1 - F2| per axis: continuous everywhere, in particular at ±eta."""
    law = make_law(LawParams())
    dv = np.abs(law(w1, DT) - law(w2, DT))
    assert np.all(dv <= ALPHA * np.abs(w1 - w2) * (1 + 1e-12) + 1e-15)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_deadband_continuity_at_eta(sign):
    law = make_law(LawParams())
    for i in range(6):
        for eps in (1e-3, 1e-6, 1e-9):
            w = np.zeros(6)
            w[i] = sign * (ETA[i] + eps)
            assert abs(law(w, DT)[i]) == pytest.approx(ALPHA[i] * eps, rel=1e-6)
            w[i] = sign * ETA[i]
            assert law(w, DT)[i] == 0.0


@pytest.mark.parametrize("kind", registry.names("law"))  # every registered law
@given(w=wrenches)
@settings(max_examples=50)
def test_odd_function(kind, w):
    a, b = make_law(LawParams(kind=kind)), make_law(LawParams(kind=kind))
    for _ in range(3):  # a few steps so the mass-damper state matters
        np.testing.assert_array_equal(a(w, DT), -b(-w, DT))


@pytest.mark.parametrize("kind", registry.names("law"))  # every registered law
def test_angular_disabled_gives_zero_angular(kind):
    law = make_law(LawParams(kind=kind, angular_enabled=False))
    v = law([10.0, 10.0, 10.0, 2.0, -2.0, 2.0], DT)
    assert np.all(v[3:] == 0.0) and np.all(v[:3] != 0.0)


def test_angular_deadband_constants():
    # the documented defaults: alpha_ang = 0.4 (rad/s)/(N·m), eta_torque = 0.17 N·m
    v = make_law(LawParams())([0, 0, 0, 0.5, -0.15, -1.0], DT)
    assert v[3] == pytest.approx(0.4 * (0.5 - 0.17), abs=1e-15)
    assert v[4] == 0.0
    assert v[5] == pytest.approx(-0.4 * (1.0 - 0.17), abs=1e-15)


# ------------------------------------------------------------------------------------ sigmoid
def ref_logistic(f, vmax, c, w):
    s0 = expit(-c / w)
    return np.sign(f) * vmax * (expit((np.abs(f) - c) / w) - s0) / (1 - s0)


@given(wrenches)
def test_logistic_matches_scipy_reference(w):
    cfg = LawParams(kind="sigmoid")
    s = cfg.sigmoid
    v = make_law(cfg)(w, DT)
    np.testing.assert_allclose(v[:3], ref_logistic(w[:3], s.v_max_mps, s.force_center_n, s.force_width_n),
                               rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v[3:], ref_logistic(w[3:], s.omega_max_rps, s.torque_center_nm,
                                                   s.torque_width_nm), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("form", ["logistic", "tanh"])
@given(f1=forces, f2=forces)
def test_sigmoid_monotone_and_bounded(form, f1, f2):
    cfg = LawParams(kind="sigmoid")
    cfg.sigmoid.form = form
    law = make_law(cfg)
    lo, hi = sorted((f1, f2))
    v_lo = law([lo, 0, 0, 0, 0, 0], DT)[0]
    v_hi = law([hi, 0, 0, 0, 0, 0], DT)[0]
    assert v_lo <= v_hi
    assert abs(v_hi) <= cfg.sigmoid.v_max_mps


def test_sigmoid_undershoots_linear_for_large_forces():
    lin = make_law(LawParams())
    log = make_law(LawParams(kind="sigmoid"))
    cfg_t = LawParams(kind="sigmoid")
    cfg_t.sigmoid.form = "tanh"
    tanh = make_law(cfg_t)
    for f in np.concatenate([np.linspace(1.2, 60.0, 600), [100.0, 1e3]]):
        for sign in (1.0, -1.0):
            w = np.array([sign * f, 0, 0, 0, 0, 0])
            assert abs(log(w, DT)[0]) < abs(lin(w, DT)[0])
            if f >= 13.0:  # tanh with scale 6 N, v_max 0.15 m/s crosses the linear law near 12.6 N
                assert abs(tanh(w, DT)[0]) < abs(lin(w, DT)[0])
    # saturation: the sigmoid's speed is bounded while the linear law grows without bound
    assert log([1e3, 0, 0, 0, 0, 0], DT)[0] == pytest.approx(0.15, rel=1e-9)


def test_logistic_nonlinear_near_zero():
    """Soft deadband: slope at 0 is a small fraction of the slope at the centre (SPEC §3.6, Fig. 21)."""
    law = make_law(LawParams(kind="sigmoid"))
    s = LawParams().sigmoid
    h = 1e-6

    def slope(f):
        return (law([f + h, 0, 0, 0, 0, 0], DT)[0] - law([f - h, 0, 0, 0, 0, 0], DT)[0]) / (2 * h)

    # analytic ratio of the logistic's slopes: s'(-c/w)/s'(0) = 4 s0 (1 - s0), s0 = s(-c/w) ≈ 0.018
    s0 = expit(-s.force_center_n / s.force_width_n)
    ratio = slope(0.0) / slope(s.force_center_n)
    assert ratio == pytest.approx(4 * s0 * (1 - s0), rel=1e-5)
    assert ratio < 0.1
    # second derivative > 0 below the centre: convex, not linear
    f = np.linspace(0.5, 6.0, 12)
    v = np.array([law([x, 0, 0, 0, 0, 0], DT)[0] for x in f])
    assert np.all(np.diff(v, 2) > 0)


# ------------------------------------------------------------------------------- mass-damper
def test_mass_damper_step_response_is_analytic():
    cfg = LawParams(kind="mass_damper")
    md = cfg.mass_damper
    M = np.array([*md.mass_kg, *md.inertia_kgm2])
    D = np.array([*md.damping_ns_per_m, *md.damping_nms_per_rad])
    F = np.array([10.0, -4.0, 2.5, 0.3, -0.2, 0.05])
    law = make_law(cfg)
    for k in range(1, 200):
        v = law(F, DT)
        np.testing.assert_allclose(v, F / D * (1 - np.exp(-k * DT * D / M)), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v, F / D, rtol=1e-12)  # steady state F/D (200 steps = 67 time constants)
    law.reset()
    np.testing.assert_allclose(law(F, DT), F / D * (1 - np.exp(-DT * D / M)), rtol=1e-12)


@given(st.lists(st.floats(1e-4, 0.05), min_size=1, max_size=20), forces)
def test_mass_damper_exact_for_any_step_sequence(dts, f):
    """Exact integration: the result depends only on the elapsed time, not on how it was split."""
    law = MassDamperLaw([2.0] * 6, [40.0] * 6)
    for dt in dts:
        v = law([f] * 6, dt)
    np.testing.assert_allclose(v, f / 40.0 * (1 - np.exp(-sum(dts) * 20.0)), rtol=1e-9, atol=1e-15)


def test_mass_damper_release_decays_with_time_constant():
    law = MassDamperLaw([0.5] * 6, [80.0] * 6)
    for _ in range(500):
        law([8.0] * 6, DT)
    v0 = law.velocity[0]
    for k in range(1, 10):
        assert law([0.0] * 6, DT)[0] == pytest.approx(v0 * math.exp(-k * DT * 160.0), rel=1e-12)


def test_mass_damper_nan_does_not_poison_state():
    law = MassDamperLaw([0.5] * 6, [80.0] * 6)
    good = law([8.0] * 6, DT)
    assert np.all(np.isnan(law([math.nan] + [8.0] * 5, DT)))
    np.testing.assert_array_equal(law.velocity, good)


def test_nan_propagates_through_stateless_laws():
    for kind in ("deadband", "sigmoid"):
        v = make_law(LawParams(kind=kind))([math.nan, 0, 0, 0, 0, 0], DT)
        assert math.isnan(v[0]) and np.all(v[1:] == 0.0)


def test_bad_inputs_raise_clear_errors():
    law = make_law(LawParams(kind="mass_damper"))
    with pytest.raises(ValueError, match="dt must be a positive"):
        law([1.0] * 6, 0.0)
    with pytest.raises(ValueError, match="expected 6 numbers"):
        make_law(LawParams())([1.0, 2.0], DT)
    with pytest.raises(ValueError, match="expected 6 numbers"):
        make_law(LawParams())("abcdef", DT)
    with pytest.raises(ValueError, match="gains alpha must be positive"):
        DeadbandLaw([0.0, 1, 1], [0, 0, 0], [1, 1, 1], [0, 0, 0])
    with pytest.raises(ValueError, match="form must be"):
        SigmoidLaw("cubic", [1] * 6, [1] * 6, [1] * 6, [1] * 6)
