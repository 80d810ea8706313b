"""Safety supervisor: input checks, fault latch and stop ramp, and the command limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from powersteer.core.params import SafetyParams
from powersteer.core.safety import SafetySupervisor
from powersteer.core.types import ProbeSample, Reason, RobotState, WrenchSample

PERIOD = 0.002
CFG = SafetyParams()
VMAX, WMAX = CFG.max_linear_speed_mps, CFG.max_angular_speed_rps
DV, DW = CFG.max_linear_accel_mps2 * PERIOD, CFG.max_angular_accel_rps2 * PERIOD
HOME = np.array([0.1, -0.45, 0.35])  # well inside the default box
T = 100.0

speed = st.floats(-5.0, 5.0, allow_nan=False)
twists = st.lists(speed, min_size=6, max_size=6).map(np.array)


def samples(t=T, wrench=None, probe=None, pose=None, running=True, ages=(0.0, 0.0, 0.0)):
    w = WrenchSample(t - ages[0], 1, np.zeros(6) if wrench is None else np.asarray(wrench, float))
    p = ProbeSample(t - ages[1], 1, np.zeros(3) if probe is None else np.asarray(probe, float))
    pose6 = np.array([*HOME, math.pi, 0, 0]) if pose is None else np.asarray(pose, float)
    r = RobotState(t - ages[2], pose6, np.zeros(6), running=running)
    return r, w, p


def healthy(sup, t=T):
    return sup.check(t, *samples(t))


def settle(sup, twist, pos=HOME, probe=None, n=400):
    """Repeat a constant target until the slew limiter has reached it."""
    for _ in range(n):
        out, reasons = sup.limit(twist, pos, probe, ())
    return out, reasons


def lin(v):
    return math.hypot(*v[:3])


def ang(v):
    return math.hypot(*v[3:])


# ------------------------------------------------------------------------------- checks
def test_healthy_inputs_give_no_reasons():
    sup = SafetySupervisor(CFG, PERIOD)
    assert healthy(sup) == ()
    assert sup.probe_ok
    out, reasons = sup.limit([0.001, 0, 0, 0, 0, 0], HOME, [0, 0, 2.0], ())
    assert reasons == () and out[0] == 0.001


@pytest.mark.parametrize(
    "kw, reason",
    [
        (dict(wrench=[math.nan, 0, 0, 0, 0, 0]), Reason.NAN_INPUT),
        (dict(wrench=[0, 0, 0, 0, math.inf, 0]), Reason.NAN_INPUT),
        (dict(probe=[0, math.nan, 0]), Reason.NAN_INPUT),
        (dict(pose=[0.1, math.nan, 0.3, 0, 0, 0]), Reason.NAN_INPUT),
        (dict(ages=(0.0251, 0.0, 0.0)), Reason.WRIST_STALE),
        (dict(ages=(0.0, 0.0, 0.0501)), Reason.ROBOT_STALE),
        (dict(running=False), Reason.ROBOT_FAULT),
        (dict(wrench=[100.0, 100.0, 50.1, 0, 0, 0]), Reason.WRIST_FORCE_LIMIT),  # |f| = 150.03 N
    ],
)
def test_each_fault_is_found_and_latches(kw, reason):
    sup = SafetySupervisor(CFG, PERIOD)
    found = sup.check(T, *samples(**kw))
    assert found == (reason,)
    out, reasons = sup.limit([0.1, 0, 0, 0, 0, 0], HOME, None, found)
    assert reason in reasons and Reason.FAULT_STOP in reasons and sup.latched


def test_thresholds_are_inclusive_of_healthy_values():
    sup = SafetySupervisor(CFG, PERIOD)
    # just inside the stale ages and exactly at the force limit (|f| = 150 N): still healthy
    ages = (CFG.wrist_stale_s - 1e-9, CFG.probe_stale_s - 1e-9, CFG.robot_stale_s - 1e-9)
    assert sup.check(T, *samples(ages=ages, wrench=[100.0, 100.0, 50.0, 0, 0, 0])) == ()


def test_missing_samples():
    sup = SafetySupervisor(CFG, PERIOD)
    r, w, p = samples()
    assert sup.check(T, r, None, p) == (Reason.WRIST_STALE,)
    assert sup.check(T, None, w, p) == (Reason.ROBOT_STALE,)
    assert sup.check(T, r, w, None) == (Reason.PROBE_STALE,)
    assert sup.check(T, None, None, None) == (Reason.WRIST_STALE, Reason.PROBE_STALE, Reason.ROBOT_STALE)


def test_probe_stale_is_a_degradation_unless_required():
    sup = SafetySupervisor(CFG, PERIOD)
    found = sup.check(T, *samples(ages=(0.0, 0.051, 0.0)))
    assert found == (Reason.PROBE_STALE,) and not sup.probe_ok
    out, reasons = sup.limit([0.001, 0, 0, 0, 0, 0], HOME, None, found)
    assert reasons == (Reason.PROBE_STALE,) and not sup.latched and out[0] == 0.001

    strict = SafetySupervisor(SafetyParams(require_probe=True), PERIOD)
    found = strict.check(T, *samples(ages=(0.0, 0.051, 0.0)))
    out, reasons = strict.limit([0.001, 0, 0, 0, 0, 0], HOME, None, found)
    assert strict.latched and Reason.FAULT_STOP in reasons and Reason.PROBE_STALE in reasons


def test_limit_catches_non_finite_values_computed_downstream():
    for args in (([math.nan, 0, 0, 0, 0, 0], HOME, None), ([0] * 6, [0.1, math.inf, 0.3], None),
                 ([0] * 6, HOME, [0, 0, math.nan])):
        sup = SafetySupervisor(CFG, PERIOD)
        out, reasons = sup.limit(*args, ())
        assert reasons == (Reason.NAN_INPUT, Reason.FAULT_STOP) and np.all(np.isfinite(out))
    sup = SafetySupervisor(CFG, PERIOD)
    out, reasons = sup.limit([0] * 6, None, None, ())  # position unknown
    assert Reason.ROBOT_STALE in reasons and sup.latched


# ---------------------------------------------------------------------------- fault ramp
@pytest.mark.parametrize("n_stop", [1, 3, 7])
def test_fault_ramp_linear_to_exact_zero_and_latched(n_stop):
    sup = SafetySupervisor(SafetyParams(fault_stop_cycles=n_stop), PERIOD)
    v0, _ = settle(sup, [0.2, -0.1, 0.05, 0.5, 0.2, -0.3])
    assert lin(v0) == pytest.approx(math.hypot(0.2, 0.1, 0.05))
    found = sup.check(T, *samples(ages=(1.0, 0, 0)))  # wrist stream died
    outs = []
    for k in range(1, n_stop + 1):
        out, reasons = sup.limit(v0 * 3, HOME, None, found)  # the law still asks for more
        assert Reason.FAULT_STOP in reasons and Reason.WRIST_STALE in reasons
        np.testing.assert_allclose(out, v0 * (1 - k / n_stop), atol=1e-15)
        outs.append(out)
    assert np.all(outs[-1] == 0.0)
    norms = [lin(o) + ang(o) for o in [v0, *outs]]
    assert all(b <= a for a, b in zip(norms, norms[1:], strict=False))  # never grows
    # faster than the slew limit: 0.23 m/s gone in n_stop cycles
    # stays zero, even with healthy inputs, until re-armed
    for _ in range(50):
        found = healthy(sup)
        out, reasons = sup.limit([0.2, 0, 0, 0, 0, 0], HOME, None, found)
        assert np.all(out == 0.0) and reasons == (Reason.FAULT_STOP,)
    assert sup.rearm() and not sup.latched
    out, reasons = sup.limit([0.2, 0, 0, 0, 0, 0], HOME, None, healthy(sup))
    assert out[0] == pytest.approx(DV) and reasons == (Reason.ACCEL_CAP,)  # restarts from zero


def test_rearm_refused_while_faulty_or_ramping():
    sup = SafetySupervisor(CFG, PERIOD)
    settle(sup, [0.1, 0, 0, 0, 0, 0])
    found = sup.check(T, *samples(running=False))
    sup.limit([0.1, 0, 0, 0, 0, 0], HOME, None, found)
    assert not sup.rearm()  # ramp not finished, robot still faulted
    for _ in range(5):
        found = sup.check(T, *samples(running=False))
        sup.limit([0.1, 0, 0, 0, 0, 0], HOME, None, found)
    assert not sup.rearm() and sup.latched  # still faulted
    sup.check(T, *samples())
    assert sup.rearm()


def test_rearm_refused_mid_ramp_even_if_healthy():
    sup = SafetySupervisor(CFG, PERIOD)
    settle(sup, [0.1, 0, 0, 0, 0, 0])
    sup.limit([0.1, 0, 0, 0, 0, 0], HOME, None, (Reason.NAN_INPUT,))
    healthy(sup)
    assert not sup.rearm()


@settings(max_examples=60, deadline=None)
@given(
    targets=st.lists(twists, min_size=5, max_size=60),
    fault_at=st.integers(0, 59),
    kind=st.sampled_from(["nan_wrench", "stale", "nan_twist", "robot"]),
)
def test_no_input_ever_produces_output_above_the_caps(targets, fault_at, kind):
    """NaN inputs, stale samples, and targets far above the caps: the output stays within the caps;
    after the fault it is zero within fault_stop_cycles and never grows."""
    sup = SafetySupervisor(CFG, PERIOD)
    since = None
    prev = None
    for i, tw in enumerate(targets):
        if i >= fault_at:
            if kind == "nan_wrench":
                found = sup.check(T, *samples(wrench=[0, math.nan, 0, 0, 0, 0]))
            elif kind == "stale":
                found = sup.check(T, *samples(ages=(0.03, 0.0, 0.0)))
            elif kind == "robot":
                found = sup.check(T, *samples(running=False))
            else:
                found = healthy(sup)
                tw = tw.copy()
                tw[i % 6] = math.nan
            since = i if since is None else since
        else:
            found = healthy(sup)
        out, reasons = sup.limit(tw, HOME, None, found)
        assert lin(out) <= VMAX * (1 + 1e-12) and ang(out) <= WMAX * (1 + 1e-12)
        assert np.all(np.isfinite(out))
        if since is not None:
            assert Reason.FAULT_STOP in reasons
            if i - since + 1 >= CFG.fault_stop_cycles:
                assert np.all(out == 0.0)
            if prev is not None and i > since:
                assert np.all(np.abs(out) <= np.abs(prev))
        prev = out


# ------------------------------------------------------------------------- healthy limits
@settings(max_examples=80, deadline=None)
@given(st.lists(twists, min_size=2, max_size=80))
def test_slew_and_caps_on_the_healthy_path(targets):
    sup = SafetySupervisor(CFG, PERIOD)
    prev = np.zeros(6)
    for tw in targets:
        out, reasons = sup.limit(tw, HOME, None, healthy(sup))
        assert math.hypot(*(out[:3] - prev[:3])) <= DV * (1 + 1e-9)
        assert math.hypot(*(out[3:] - prev[3:])) <= DW * (1 + 1e-9)
        assert lin(out) <= VMAX * (1 + 1e-12) and ang(out) <= WMAX * (1 + 1e-12)
        assert (Reason.ACCEL_CAP in reasons) == (not np.allclose(out, _capped(tw), atol=1e-15, rtol=0))
        prev = out


def _capped(tw):
    v, w = tw[:3], tw[3:]
    v = v * min(1.0, VMAX / max(np.linalg.norm(v), 1e-300))
    w = w * min(1.0, WMAX / max(np.linalg.norm(w), 1e-300))
    return np.concatenate([v, w])


@given(twists)
@settings(deadline=None)
def test_speed_caps_keep_direction(tw):
    sup = SafetySupervisor(CFG, PERIOD)
    out, reasons = settle(sup, tw, n=1000)
    np.testing.assert_allclose(out, _capped(tw), atol=1e-12)
    assert (Reason.SPEED_CAP in reasons) == (lin(tw) > VMAX)
    assert (Reason.ANGULAR_SPEED_CAP in reasons) == (ang(tw) > WMAX)


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("face", ["min", "max"])
def test_workspace_removes_only_the_outward_component(axis, face):
    sup = SafetySupervisor(CFG, PERIOD)
    p = HOME.copy()
    p[axis] = (CFG.workspace_min_m if face == "min" else CFG.workspace_max_m)[axis]
    outward = -1.0 if face == "min" else 1.0
    tw = np.array([0.06, -0.05, 0.04, 0.3, -0.2, 0.1])
    tw[axis] = 0.07 * outward
    out, reasons = settle(sup, tw, pos=p)
    expected = tw.copy()
    expected[axis] = 0.0
    np.testing.assert_allclose(out, expected, atol=1e-15)
    assert Reason.WORKSPACE in reasons
    # moving back into the box is untouched
    tw[axis] = -tw[axis]
    out, reasons = settle(sup, tw, pos=p)
    np.testing.assert_allclose(out, tw, atol=1e-15)
    assert Reason.WORKSPACE not in reasons


def test_workspace_braking_curve_and_box_kept_in_closed_loop():
    """Pushing at full speed toward a face: speed follows sqrt(2 a_b d); the TCP stops at the face
    (ideal velocity tracking), and the slew limit holds throughout."""
    sup = SafetySupervisor(CFG, PERIOD)
    a_b = CFG.max_linear_accel_mps2 / math.sqrt(3.0)
    p = np.array([0.5, 0.0, 0.4])
    prev = np.zeros(6)
    for _ in range(3000):
        out, reasons = sup.limit([1.0, 0, 0, 0, 0, 0], p, None, ())
        assert math.hypot(*(out[:3] - prev[:3])) <= DV * (1 + 1e-9)
        d = CFG.workspace_max_m[0] - p[0]
        assert out[0] <= math.sqrt(2 * a_b * max(d, 0.0)) + DV
        p = p + out[:3] * PERIOD
        prev = out
    assert p[0] <= CFG.workspace_max_m[0] + 1e-5
    assert p[0] >= CFG.workspace_max_m[0] - 1e-3  # and it got there
    assert Reason.WORKSPACE in reasons


def test_probe_force_limit_removes_motion_into_the_patient_only():
    sup = SafetySupervisor(CFG, PERIOD)
    limit = CFG.probe_force_limit_n
    tw = np.array([0.05, 0.02, -0.1, 0.2, 0, 0])
    out, reasons = settle(sup, tw, probe=[0.0, 0.0, limit])  # at the limit, skin pushes up
    np.testing.assert_allclose(out, [0.05, 0.02, 0.0, 0.2, 0, 0], atol=1e-15)
    assert Reason.PROBE_FORCE_LIMIT in reasons
    retreat = np.array([0.05, 0.02, 0.1, 0.2, 0, 0])
    out, reasons = settle(sup, retreat, probe=[0.0, 0.0, limit + 5])
    np.testing.assert_allclose(out, retreat, atol=1e-15)
    out, reasons = settle(sup, tw, probe=[0.0, 0.0, limit * 0.99])  # below: untouched
    np.testing.assert_allclose(out, tw, atol=1e-15)
    assert reasons == ()


@given(twists.map(lambda t: t * 0.04), st.lists(st.floats(-1, 1), min_size=3, max_size=3))
@settings(deadline=None)
def test_probe_force_limit_any_direction(tw, d):
    dirn = np.array(d)
    if np.linalg.norm(dirn) < 1e-2:
        dirn = np.array([0, 0, 1.0])
    n = dirn / np.linalg.norm(dirn)
    sup = SafetySupervisor(CFG, PERIOD)
    out, reasons = settle(sup, tw, probe=30.0 * n, n=600)
    expected = tw.copy()  # the probe limit comes first, then the speed caps
    vn = tw[:3] @ n
    if vn < 0:
        expected[:3] -= vn * n
    np.testing.assert_allclose(out, _capped(expected), atol=1e-12)
    assert out[:3] @ n >= -1e-12


def test_probe_force_limit_beats_the_slew_limit():
    """Moving into the patient when the force reaches the limit: stopped in the same cycle."""
    sup = SafetySupervisor(CFG, PERIOD)
    settle(sup, [0.0, 0.03, -0.1, 0, 0, 0])
    out, reasons = sup.limit([0.0, 0.03, -0.1, 0, 0, 0], HOME, [0, 0, 25.0], ())
    assert out[2] == 0.0 and out[1] == pytest.approx(0.03)
    assert Reason.PROBE_FORCE_LIMIT in reasons


def test_probe_force_limit_with_fixed_surface_normal():
    sup = SafetySupervisor(CFG, PERIOD, surface_normal_base=(0, 0, 2.0))
    # tilted measured force (friction), but the configured normal decides
    out, _ = settle(sup, [0.05, 0.0, -0.05, 0, 0, 0], probe=[-15.0, 0, 20.0])
    np.testing.assert_allclose(out, [0.05, 0, 0, 0, 0, 0], atol=1e-15)


def test_constructor_and_input_errors():
    with pytest.raises(ValueError, match="period_s"):
        SafetySupervisor(CFG, 0.0)
    with pytest.raises(ValueError, match="non-zero"):
        SafetySupervisor(CFG, PERIOD, surface_normal_base=(0, 0, 0))
    sup = SafetySupervisor(CFG, PERIOD)
    with pytest.raises(ValueError, match="twist_base: expected 6"):
        sup.limit([0, 0, 0], HOME, None, ())
    r, w, p = samples()
    w.wrench_sensor = np.zeros(3)
    with pytest.raises(ValueError, match="wrist_sample.wrench_sensor: expected 6"):
        sup.check(T, r, w, p)


def test_losing_the_probe_in_contact_latches_a_stop():
    from powersteer.core.params import SafetyParams
    from powersteer.core.safety import SafetySupervisor
    from powersteer.core.types import ProbeSample, Reason, RobotState, WrenchSample

    period = 0.002
    sup = SafetySupervisor(SafetyParams(), period, (0.0, 0.0, 1.0), contact_force_n=1.0)
    pose = [0.1, -0.45, 0.35, 3.14159, 0.0, 0.0]
    state = RobotState(0.0, np.array(pose), np.zeros(6))
    wrist = WrenchSample(0.0, 1, np.zeros(6))
    probe = ProbeSample(0.0, 1, np.array([0.0, 0.0, 8.0]))
    v = [0.05, 0.0, 0.0, 0.0, 0.0, 0.0]
    t = 0.0
    for _ in range(10):                       # touching the patient at 8 N, moving sideways
        t += period
        state.t = wrist.t = probe.t = t
        found = sup.check(t, state, wrist, probe)
        out, _ = sup.limit_list(list(v), pose[:3], [0.0, 0.0, 8.0], found)
    assert out[0] > 0.0
    cmds = []
    for _ in range(40):                       # the probe stream stops; the wrist and the robot stay fresh
        t += period
        state.t = wrist.t = t
        found = sup.check(t, state, wrist, probe)
        out, reasons = sup.limit_list(list(v), pose[:3], None, found)
        cmds.append(out[0])
    assert Reason.PROBE_LOST_IN_CONTACT in reasons and Reason.FAULT_STOP in reasons
    assert sup.latched and cmds[-1] == 0.0
    # the same loss in air is only a degradation (contact logic off), as before
    air = SafetySupervisor(SafetyParams(), period, (0.0, 0.0, 1.0), contact_force_n=1.0)
    t = 0.0
    for k in range(40):
        t += period
        state.t = wrist.t = t
        found = air.check(t, state, wrist, probe if k < 5 else None)
        out, reasons = air.limit_list(list(v), pose[:3], [0.0, 0.0, 0.1] if k < 5 else None, found)
    assert not air.latched and out[0] > 0.0 and Reason.PROBE_LOST_IN_CONTACT not in reasons
