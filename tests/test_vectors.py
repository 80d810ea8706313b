"""The plain-float wrench and twist helpers (core/vectors.py) against the tested numpy functions they stand in for
on the controller's hot path (frames.rotate_wrench, frames.transport_wrench, fixtures.contact_compensate) and
against the rigid-body formulas written out with numpy."""

import math

import numpy as np
import pytest

from powersteer.core import vectors as vec
from powersteer.core.fixtures import contact_compensate, contact_gate
from powersteer.core.frames import rotate_wrench, rotvec_to_matrix, rotvec_to_rows, transport_wrench

RNG = np.random.default_rng(12)
CASES = [(RNG.normal(size=3) * 2.0, RNG.normal(size=6) * [5, 5, 5, 0.5, 0.5, 0.5], RNG.normal(size=3) * 0.2)
         for _ in range(200)]


@pytest.mark.parametrize("rv, w, p", CASES[:50])
def test_rotate_wrench_matches_numpy(rv, w, p):
    R = rotvec_to_matrix(rv)
    got = vec.rotate_wrench(R.tolist(), w.tolist())
    np.testing.assert_allclose(got, rotate_wrench(R, w), rtol=0, atol=1e-14)
    np.testing.assert_allclose(got, np.concatenate([R @ w[:3], R @ w[3:]]), rtol=0, atol=1e-14)
    assert vec.mat_vec(rotvec_to_rows(*rv), *w[:3]) == pytest.approx(R @ w[:3], abs=1e-14)


def test_transport_wrench_equals_frames_version_exactly():
    for _, w, p in CASES:
        got = vec.transport_wrench(p.tolist(), w.tolist())
        # frames.transport_wrench with the identity rotation computes in the same order: bit-identical
        assert got == transport_wrench(np.eye(3), p, w).tolist()
        # tau' = tau + p x f; the force is unchanged
        np.testing.assert_allclose(got[3:], w[3:] + np.cross(p, w[:3]), rtol=0, atol=1e-14)
        assert got[:3] == w[:3].tolist()


def test_transport_wrench_physics_lever():
    # 10 N down acting 0.1 m along +x of the new reference point (p = (0.1, 0, 0), no moment where it acts):
    # about the new point, p x f = (0.1, 0, 0) x (0, 0, -10) = (0, 1, 0) N·m
    got = vec.transport_wrench((0.1, 0.0, 0.0), [0.0, 0.0, -10.0, 0.0, 0.0, 0.0])
    assert got == pytest.approx([0, 0, -10, 0, 1.0, 0], abs=1e-15)


def test_remove_force_at_equals_contact_compensate_exactly():
    for _, w, r in CASES:
        f = RNG.normal(size=3) * 4.0
        got = vec.remove_force_at(w.tolist(), f.tolist(), r.tolist())
        assert got == contact_compensate(w, f, r).tolist()
        expect = np.concatenate([w[:3] - f, w[3:] - np.cross(r, f)])
        np.testing.assert_allclose(got, expect, rtol=0, atol=1e-14)


def test_twist_at_is_the_rigid_body_velocity():
    for _, t, p in CASES:
        got = vec.twist_at(t.tolist(), p.tolist())
        # the new point sits at -p from the old reference point: v' = v + w x (-p)
        np.testing.assert_allclose(got[:3], t[:3] + np.cross(t[3:], -p), rtol=0, atol=1e-14)
        assert got[3:] == t[3:].tolist()
    # a pure rotation of 1 rad/s about z at a point 0.1 m along +y of the new point: the new point moves at +0.1 m/s
    # along x (v' = -w x p = -(0, 0, 1) x (0, 0.1, 0) = (0.1, 0, 0))
    assert vec.twist_at([0, 0, 0, 0, 0, 1.0], (0.0, 0.1, 0.0)) == pytest.approx([0.1, 0, 0, 0, 0, 1.0], abs=1e-15)


def test_contact_gate_fades_in_between_the_thresholds():
    lo, hi = 0.3, 1.0
    assert contact_gate((0.0, 0.0, 0.2), lo, hi) == (0.0, 0.0, 0.0)      # in air: nothing subtracted
    assert contact_gate((0.0, 0.0, 2.0), lo, hi) == (0.0, 0.0, 2.0)      # in contact: all of it
    gx, gy, gz = contact_gate((0.0, 0.6, 0.0), lo, hi)                   # halfway in magnitude: ~43 % of it
    assert (gx, gz) == (0.0, 0.0) and gy == pytest.approx(0.6 * (0.6 - lo) / (hi - lo), rel=1e-15)
    # continuous at both ends
    assert math.hypot(*contact_gate((0.0, 0.0, hi - 1e-12), lo, hi)) == pytest.approx(hi, abs=1e-9)
    assert math.hypot(*contact_gate((0.0, 0.0, lo + 1e-12), lo, hi)) == pytest.approx(0.0, abs=1e-9)
