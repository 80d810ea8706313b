"""Contact compensation (SPEC §3.5 eq. 12) and virtual fixtures (SPEC §3.7)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from powersteer.core.fixtures import (
    ContactHalfSpace,
    FixtureParams,
    LineFixture,
    NoFixture,
    PlaneFixture,
    contact_compensate,
    make_fixture,
)

num = st.floats(-10.0, 10.0, allow_nan=False)
vec3 = st.lists(num, min_size=3, max_size=3).map(np.array)
vec6 = st.lists(num, min_size=6, max_size=6).map(np.array)
unit3 = vec3.filter(lambda v: np.linalg.norm(v) > 1e-3).map(lambda v: v / np.linalg.norm(v))


# ---------------------------------------------------------------------------- compensation
@given(vec6, vec3, vec3)
def test_compensation_recovers_the_hand_wrench(hand, probe, lever):
    """The wrist feels the hand plus the patient's force on the probe, acting at the lever arm."""
    wrist_force_only = hand.copy()
    wrist_force_only[:3] += probe
    np.testing.assert_allclose(contact_compensate(wrist_force_only, probe), hand, atol=1e-12)
    wrist = wrist_force_only.copy()
    wrist[3:] += np.cross(lever, probe)  # moment of the probe force about the wrist sensor
    np.testing.assert_allclose(contact_compensate(wrist, probe, lever), hand, atol=1e-11)
    np.testing.assert_allclose(contact_compensate(wrist[:3], probe), hand[:3], atol=1e-12)


def test_compensation_sign_convention_pressing_down():
    # hand pushes down 10 N onto a horizontal patient; the skin pushes the probe up 10 N; static
    hand = np.array([0.0, 0.0, -10.0, 0, 0, 0])
    probe_force_base = np.array([0.0, 0.0, 10.0])
    wrist = hand.copy()
    wrist[:3] += probe_force_base  # the wrist sensor reads zero net force
    assert np.allclose(wrist[:3], 0.0)
    np.testing.assert_allclose(contact_compensate(wrist, probe_force_base), hand)


def test_compensation_without_probe_and_bad_shapes():
    w = np.array([1.0, 2, 3, 4, 5, 6])
    out = contact_compensate(w, None)
    np.testing.assert_array_equal(out, w)
    assert out is not w
    with pytest.raises(ValueError, match="3-vector force or a 6-vector"):
        contact_compensate([1.0, 2.0], [0, 0, 1])
    with pytest.raises(ValueError, match="expected 3 numbers"):
        contact_compensate(w, [0, 1])
    with pytest.raises(ValueError, match="needs a 6-vector"):
        contact_compensate(w[:3], [0, 0, 1], [0, 0, 0.1])


# ----------------------------------------------------------------------------- half-space
def engaged_halfspace(normal=(0.0, 0.0, 1.0)):
    fx = ContactHalfSpace(normal, engage_force_n=1.0, release_force_n=0.5)
    fx.update_contact([0.0, 0.0, 5.0])
    assert fx.engaged
    return fx


@given(vec6)
def test_halfspace_removes_exactly_the_upward_component(v):
    fx = make_fixture(FixtureParams())
    out, active = fx.apply(v, None, [0.3, -0.2, 4.0])
    assert active
    expected = v.copy()
    expected[2] = min(v[2], 0.0)
    np.testing.assert_array_equal(out, expected)
    assert fx.modified == (v[2] > 0)


@given(vec6, unit3)
def test_halfspace_any_normal(v, n):
    fx = engaged_halfspace(n)
    out, _ = fx.apply(v, None, 5.0 * n)
    vn = v[:3] @ n
    if vn > 0:
        assert out[:3] @ n == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(out[:3], v[:3] - vn * n, atol=1e-12)  # tangential part kept
    else:
        np.testing.assert_array_equal(out, v)
    np.testing.assert_array_equal(out[3:], v[3:])


@given(vec6)
def test_halfspace_released_changes_nothing(v):
    fx = make_fixture(FixtureParams())
    out, active = fx.apply(v, None, [0.0, 0.0, 0.2])
    assert not active and not fx.modified
    np.testing.assert_array_equal(out, v)
    out, active = fx.apply(v, None, None)  # no usable probe reading
    assert not active
    np.testing.assert_array_equal(out, v)


def test_halfspace_hysteresis():
    fx = make_fixture(FixtureParams(engage_force_n=1.0, release_force_n=0.5))
    up = np.array([0, 0, 0.05, 0, 0, 0])
    states = []
    for fz in [0.0, 0.8, 0.99, 1.0, 0.7, 0.5, 0.49, 0.8, 0.99, 1.2, 0.51]:
        out, active = fx.apply(up, None, [0.0, 0.0, fz])
        states.append(active)
        assert out[2] == (0.0 if active else 0.05)
    assert states == [False, False, False, True, True, True, False, False, False, True, True]
    # the force magnitude counts, whatever its direction (friction tilts it)
    fx.reset()
    assert fx.apply(up, None, [0.8, 0.0, 0.7])[1]  # |F| = 1.06 N
    assert fx.apply(up, None, None)[1] is False    # probe lost: released


# -------------------------------------------------------------------------- plane and line
def _basis(n):
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


@given(vec6, unit3, vec3, num, num, st.floats(0.0, 20.0))
def test_plane_keeps_tangent_motion_removes_normal(v, n, p0, a, b, k):
    t1, t2 = _basis(n)
    fx = PlaneFixture(p0, n, k)
    on_plane = p0 + a * t1 + b * t2
    out, active = fx.apply(v, on_plane, None)
    assert active
    assert out[:3] @ n == pytest.approx(0.0, abs=1e-9)
    for t in (t1, t2):
        assert out[:3] @ t == pytest.approx(v[:3] @ t, abs=1e-9)
    np.testing.assert_array_equal(out[3:], v[3:])


@given(vec6, unit3, num, st.floats(0.0, 20.0))
def test_plane_pulls_back_proportionally(v, n, d, k):
    fx = PlaneFixture([0.1, -0.2, 0.3], n, k)
    out, _ = fx.apply(v, np.array([0.1, -0.2, 0.3]) + d * n, None)
    assert out[:3] @ n == pytest.approx(-k * d, abs=1e-9)
    t1, t2 = _basis(n)
    assert out[:3] @ t1 == pytest.approx(v[:3] @ t1, abs=1e-9)


@given(vec6, unit3, vec3, num, num, num, st.floats(0.0, 20.0))
def test_line_keeps_motion_along_line_only(v, u, p0, s, a, b, k):
    t1, t2 = _basis(u)
    fx = LineFixture(p0, u, k)
    out, active = fx.apply(v, p0 + s * u, None)  # on the line
    assert active
    np.testing.assert_allclose(out[:3], (v[:3] @ u) * u, atol=1e-9)
    # off the line: the along-line motion is unchanged, the offset is pulled back at rate k
    off = a * t1 + b * t2
    out, _ = fx.apply(v, p0 + s * u + off, None)
    assert out[:3] @ u == pytest.approx(v[:3] @ u, abs=1e-9)
    np.testing.assert_allclose(out[:3] - (out[:3] @ u) * u, -k * off, atol=1e-9)
    np.testing.assert_array_equal(out[3:], v[3:])


def test_pull_back_converges_to_the_constraint():
    """Integrating the fixture's output, the distance decays as exp(-k t)."""
    k, dt = 5.0, 0.002
    fx = make_fixture(FixtureParams(kind="line", line_point_m=(0, 0, 0.2), line_direction=(0, 1, 0),
                                    line_stiffness_per_s=k))
    p = np.array([0.01, 0.0, 0.2])
    for _ in range(500):  # 1 s, pushing sideways and along
        v, _ = fx.apply([0.05, 0.02, -0.03, 0, 0, 0], p, None)
        p = p + v[:3] * dt
    assert p[0] == pytest.approx(0.01 * (1 - k * dt) ** 500, rel=1e-9)
    assert p[1] == pytest.approx(0.02 * 1.0, rel=1e-9)
    assert p[2] == pytest.approx(0.2, abs=1e-12)


def test_factory_and_errors():
    assert isinstance(make_fixture(FixtureParams(kind="none")), NoFixture)
    assert isinstance(make_fixture(FixtureParams(kind="plane")), PlaneFixture)
    assert isinstance(make_fixture(FixtureParams(kind="line")), LineFixture)
    out, active = make_fixture(FixtureParams(kind="none")).apply([1, 2, 3, 4, 5, 6], None, [0, 0, 9])
    assert not active and out.tolist() == [1, 2, 3, 4, 5, 6]
    with pytest.raises(ValueError, match="needs the TCP position"):
        make_fixture(FixtureParams(kind="plane")).apply([0] * 6, None, None)
    with pytest.raises(ValueError, match="non-zero"):
        ContactHalfSpace([0, 0, 0], 1.0, 0.5)
    with pytest.raises(ValueError, match="release_force_n"):
        ContactHalfSpace([0, 0, 1], 1.0, 1.5)
    with pytest.raises(ValueError, match="expected 6 numbers"):
        make_fixture(FixtureParams()).apply([0, 0, 1], None, None)


def test_half_space_releases_for_a_deliberate_pull_only():
    fx = ContactHalfSpace((0, 0, 1), engage_force_n=1.0, release_force_n=0.5, pull_release_n=2.0)
    up = [0.0, 0.0, 0.05, 0.0, 0.0, 0.0]
    probe = [0.0, 0.0, 8.0]
    v, active = fx.apply_list(list(up), None, probe, [0.0, 0.0, 1.9])   # below the pull threshold: held
    assert active and v[2] == 0.0 and fx.modified
    v, active = fx.apply_list(list(up), None, probe, [0.0, 0.0, 2.1])   # a pull: the probe may lift
    assert active and v[2] == 0.05 and not fx.modified
    v, active = fx.apply_list(list(up), None, probe, None)              # hand force unknown: held
    assert v[2] == 0.0
    seed = ContactHalfSpace((0, 0, 1), 1.0, 0.5)                         # the seed's fixture ignores the hand
    v, _ = seed.apply_list(list(up), None, probe, [0.0, 0.0, 50.0])
    assert v[2] == 0.0


def test_pull_release_needs_a_sustained_pull():
    fx = ContactHalfSpace((0, 0, 1), 1.0, 0.5, pull_release_n=2.0, pull_release_cycles=3)
    up, probe, pull = [0.0, 0.0, 0.05, 0.0, 0.0, 0.0], [0.0, 0.0, 8.0], [0.0, 0.0, 3.0]
    out = [fx.apply_list(list(up), None, probe, pull)[0][2] for _ in range(4)]
    assert out == [0.0, 0.0, 0.05, 0.05]                              # held for 2 cycles, lifts on the 3rd
    fx.apply_list(list(up), None, probe, [0.0, 0.0, 0.0])             # the pull stops: the dwell restarts
    assert fx.apply_list(list(up), None, probe, pull)[0][2] == 0.0
