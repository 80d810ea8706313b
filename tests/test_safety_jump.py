"""The sensor jump test of the safety supervisor (bias jump, wrist and probe disagreeing; issue 8).

Known answers on synthetic 100 Hz streams: the residual r = wrist - probe is the hand's force, the torque left after
the hand's force acts at the grip point and the contact's at the TCP is the hand's twist. A force step with no
torque (a slipped zero) and a probe step the wrist did not feel are faults; a hand step at the grip, a release and
a touch-down are not. The default levers are those of the default frames (sensor origin 5 cm above the grip point,
3 cm off axis; 20 cm above the TCP)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from powersteer.config import Config
from powersteer.core.params import SafetyParams
from powersteer.core.safety import SafetySupervisor
from powersteer.core.types import Reason

CFG = SafetyParams()
PERIOD = 0.002
DT = 0.01   # the wrist sensor's 100 Hz
_frames = Config().frames
GRIP = np.subtract(_frames.grip_point_tcp_m, _frames.wrist_origin_tcp_m)   # sensor origin -> grip (TCP = base here)
TCP = -np.asarray(_frames.wrist_origin_tcp_m, float)                         # sensor origin -> TCP
NOISE = np.array([0.33, 0.30, 0.09, 0.03, 0.03, 0.03])   # twin.wrist.noise_std
PNOISE = 0.05


def wrench(hand, contact=(0.0, 0.0, 0.0), twist=(0.0, 0.0, 0.0), bias=(0.0,) * 6):
    """The wrist wrench (base frame, about the sensor origin) of a hand force at the grip and a contact at the TCP."""
    h, c = np.asarray(hand, float), np.asarray(contact, float)
    f = h + c
    tq = np.cross(GRIP, h) + np.cross(TCP, c) + np.asarray(twist, float)
    return np.concatenate([f, tq]) + np.asarray(bias, float)


def run(sup, t0, n, wrist_fn, probe_fn, rng=None):
    """Feed ``n`` wrist samples from ``t0``; returns [(t, newly found jump)]."""
    out = []
    for k in range(n):
        t = t0 + k * DT
        w = np.asarray(wrist_fn(t), float)
        p = probe_fn(t)
        if rng is not None:
            w = w + rng.normal(0.0, NOISE)
            p = None if p is None else np.asarray(p, float) + rng.normal(0.0, PNOISE, 3)
        found = sup.observe_forces(t, w, None if p is None else np.asarray(p, float), GRIP, TCP)
        out.append((t, found))
    return out


def first(found):
    hits = [(t, f) for t, f in found if f is not None]
    return hits[0] if hits else (None, None)


def circling_hand(t):
    """A 10 N hand force turning at 0.5 Hz (the circles scenario's hand)."""
    a = math.pi * t
    return (10.0 * math.cos(a), 10.0 * math.sin(a), 0.0)


def test_a_force_bias_jump_is_a_wrist_jump_one_window_later():
    sup = SafetySupervisor(CFG, PERIOD)
    step_t = 1.0
    bias = (5.0, 0.0, 0.0, 0.0, 0.0, 0.0)   # faults.wrist_bias_jump: force only, no torque
    found = run(sup, 0.0, 200, lambda t: wrench(circling_hand(t), bias=bias if t >= step_t - 1e-9 else (0,) * 6),
                lambda t: (0.0, 0.0, 0.0), rng=np.random.default_rng(1))
    t_hit, kind = first(found)
    assert kind is Reason.WRIST_JUMP and sup.jump is Reason.WRIST_JUMP
    # declared at the first wrist sample jump_window_s after the step (4 samples: 40 ms)
    assert t_hit == pytest.approx(step_t + CFG.jump_window_s, abs=1e-9)


def test_a_latched_jump_stops_the_command_and_needs_a_rebias():
    sup = SafetySupervisor(CFG, PERIOD)
    pos = [0.1, -0.45, 0.35]
    for _ in range(200):
        sup.limit_list([0.1, 0.0, 0.0, 0.0, 0.0, 0.0], pos, None)
    run(sup, 0.0, 20, lambda t: wrench((10.0, 0, 0), bias=(5.0, 0, 0, 0, 0, 0) if t >= 0.1 else (0,) * 6),
        lambda t: None)
    assert sup.jump is Reason.WRIST_JUMP
    speeds = []
    for _ in range(CFG.fault_stop_cycles + 2):
        out, reasons = sup.limit_list([0.1, 0.0, 0.0, 0.0, 0.0, 0.0], pos, None)
        assert Reason.WRIST_JUMP in reasons and Reason.FAULT_STOP in reasons
        speeds.append(out[0])
    assert speeds[CFG.fault_stop_cycles - 1] == 0.0 and all(s == 0.0 for s in speeds[CFG.fault_stop_cycles - 1:])
    assert speeds[0] == pytest.approx(0.1 * (1 - 1 / CFG.fault_stop_cycles))
    assert not sup.rearm()              # the inputs look healthy, but the zero slipped: a rebias is needed
    sup.rebiased()
    sup.limit_list([0.0] * 6, pos, None)
    assert sup.jump is None and sup.rearm() and not sup.latched


def test_a_hand_step_at_the_grip_is_not_a_jump():
    # 3.5 N in one sample along the tool axis and 4 N across it, with the torque a force at the grip point has
    for step in ((0.0, 0.0, 3.5), (4.0, 0.0, 0.0), (0.0, -4.0, 1.0)):
        sup = SafetySupervisor(CFG, PERIOD)
        base = np.array([1.0, 0.0, -2.0])
        found = run(sup, 0.0, 100, lambda t, s=step, b=base: wrench(b + (np.asarray(s) if t >= 0.5 else 0.0)),
                    lambda t: (0.0, 0.0, 0.0), rng=np.random.default_rng(2))
        assert first(found) == (None, None), step
        assert sup.jump_candidates == 1 and sup.jump_max_benign_n > 3.0


def test_the_same_step_without_its_torque_is_a_jump():
    sup = SafetySupervisor(CFG, PERIOD)
    found = run(sup, 0.0, 100, lambda t: wrench((1.0, 0.0, -2.0), bias=(4.0, 0, 0, 0, 0, 0) if t >= 0.5 else (0,) * 6),
                lambda t: (0.0, 0.0, 0.0), rng=np.random.default_rng(3))
    assert first(found)[1] is Reason.WRIST_JUMP


def test_a_release_is_not_a_jump():
    sup = SafetySupervisor(CFG, PERIOD)
    found = run(sup, 0.0, 100, lambda t: wrench((8.0, 3.0, -1.0) if t < 0.5 else (0.0, 0.0, 0.0)),
                lambda t: (0.0, 0.0, 0.0), rng=np.random.default_rng(4))
    assert first(found) == (None, None) and sup.jump_candidates == 1


def test_a_touch_down_moves_both_sensors_and_is_not_a_jump():
    # the contact force at the TCP steps to 6 N; the probe (50 Hz) sees it one wrist sample late
    sup = SafetySupervisor(CFG, PERIOD)
    contact = lambda t: (0.0, 0.0, 6.0) if t >= 0.5 else (0.0, 0.0, 0.0)   # noqa: E731
    probe = {}

    def probe_fn(t):
        k = int(round(t / DT))
        if k % 2 == 0:
            probe["p"] = contact(t - DT)
        return probe.get("p", (0.0, 0.0, 0.0))

    found = run(sup, 0.0, 100, lambda t: wrench((0.0, 0.0, -3.0), contact(t)), probe_fn, rng=np.random.default_rng(5))
    assert first(found) == (None, None) and sup.jump_candidates >= 1


def test_a_probe_bias_jump_is_a_probe_jump():
    # hands off in contact: wrist and probe both read the 5 N contact; then the probe's zero slips by 3 N
    sup = SafetySupervisor(CFG, PERIOD)
    found = run(sup, 0.0, 100, lambda t: wrench((0.0, 0.0, 0.0), (0.0, 0.0, 5.0)),
                lambda t: (0.0, 0.0, 5.0 + (3.0 if t >= 0.5 else 0.0)), rng=np.random.default_rng(6))
    assert first(found)[1] is Reason.PROBE_JUMP


@pytest.mark.parametrize("corrected, step_n, fault", [(False, 3.0, True), (True, 3.0, False), (True, 3.7, False),
                                                      (True, 5.0, True)])
def test_a_corrected_probe_widens_the_probe_jump_bound(corrected, step_n, fault):
    """With a probe correction attached (compliant housing) the probe may disagree by up to
    jump_persist_n + jump_probe_corrected_n = 4.5 N (its touch-down transient: 3.7 N); a 5 N slip is still seen."""
    sup = SafetySupervisor(CFG, PERIOD)
    sup.probe_corrected = corrected
    found = run(sup, 0.0, 100, lambda t: wrench((0.0, 0.0, 0.0), (0.0, 0.0, 5.0)),
                lambda t: (0.0, 0.0, 5.0 + (step_n if t >= 0.5 else 0.0)), rng=np.random.default_rng(6))
    assert (first(found)[1] is Reason.PROBE_JUMP) is fault
    assert CFG.jump_persist_n + CFG.jump_probe_corrected_n == pytest.approx(4.5)


def test_attaching_a_correction_tells_the_safety_supervisor():
    from powersteer.core.controller import Controller

    ctl = Controller(Config().controller_params())
    assert ctl.safety.probe_corrected is False
    ctl.probe_correction = lambda p: p
    assert ctl.safety.probe_corrected is True
    ctl.probe_correction = None
    assert ctl.safety.probe_corrected is False


def test_a_probe_reading_a_fifth_of_the_contact_is_a_probe_jump():
    # faults.disagree: hands off, 10 N contact, the probe suddenly passes 20 % of it
    sup = SafetySupervisor(CFG, PERIOD)
    found = run(sup, 0.0, 100, lambda t: wrench((0.0, 0.0, 0.0), (0.0, 0.0, 10.0)),
                lambda t: (0.0, 0.0, 10.0 * (0.2 if t >= 0.5 else 1.0)), rng=np.random.default_rng(7))
    assert first(found)[1] is Reason.PROBE_JUMP


def test_the_probe_coming_and_going_is_not_a_jump():
    sup = SafetySupervisor(CFG, PERIOD)
    found = run(sup, 0.0, 100, lambda t: wrench((0.0, 0.0, -4.0), (0.0, 0.0, 6.0)),
                lambda t: None if 0.3 <= t < 0.6 else (0.0, 0.0, 6.0), rng=np.random.default_rng(8))
    assert first(found) == (None, None) and sup.jump_candidates == 0


def test_noise_and_a_circling_hand_never_trip_it():
    # 60 s of the twin's wrist and probe noise under the circles scenario's hand: no candidate at all (the step
    # threshold is 6.4 sigma of the per-sample noise difference)
    sup = SafetySupervisor(CFG, PERIOD)
    found = run(sup, 0.0, 6000, lambda t: wrench(circling_hand(t)), lambda t: (0.0, 0.0, 0.0),
                rng=np.random.default_rng(9))
    assert first(found) == (None, None) and sup.jump_candidates == 0


def test_steps_below_the_threshold_are_not_seen_and_zero_turns_it_off():
    sup = SafetySupervisor(CFG, PERIOD)
    small = CFG.jump_step_n * 0.8
    found = run(sup, 0.0, 100, lambda t: wrench((0.0, 0.0, 0.0), bias=(small, 0, 0, 0, 0, 0) if t >= 0.5 else (0,) * 6),
                lambda t: None)
    assert first(found) == (None, None) and sup.jump_candidates == 0
    off = SafetySupervisor(CFG.model_copy(update={"jump_step_n": 0.0}), PERIOD)
    found = run(off, 0.0, 100, lambda t: wrench((0.0, 0.0, 0.0), bias=(9.0, 0, 0, 0, 0, 0) if t >= 0.5 else (0,) * 6),
                lambda t: None)
    assert first(found) == (None, None)


def test_bad_arguments_are_named():
    sup = SafetySupervisor(CFG, PERIOD)
    with pytest.raises(ValueError, match="wrist_wrench_base"):
        sup.observe_forces(0.0, [1.0, 2.0], None, GRIP, TCP)
    # a NaN is the NaN check's business: the jump test forgets its history and reports nothing
    assert sup.observe_forces(0.0, [math.nan] * 6, None, GRIP, TCP) is None


def test_a_step_across_a_gap_or_after_a_stale_input_is_not_judged():
    # the hand's force moved while no samples came (a stall): the first sample after the gap differs by 6 N,
    # with no torque (it would be a jump without the gap)
    sup = SafetySupervisor(CFG, PERIOD)
    run(sup, 0.0, 50, lambda t: wrench((2.0, 0.0, 0.0)), lambda t: None)
    found = run(sup, 0.5 + 2 * CFG.wrist_stale_s, 50, lambda t: wrench((2.0, 0.0, 0.0), bias=(6.0, 0, 0, 0, 0, 0)),
                lambda t: None)
    assert first(found) == (None, None) and sup.jump_candidates == 0
    # a stale robot state seen by check() restarts the history too: a step right after it is not judged
    sup = SafetySupervisor(CFG, PERIOD)
    run(sup, 0.0, 50, lambda t: wrench((2.0, 0.0, 0.0)), lambda t: None)
    from powersteer.core.types import RobotState, WrenchSample

    st = RobotState(0.49 - 2 * CFG.robot_stale_s, np.array([0.1, -0.45, 0.35, math.pi, 0, 0]), np.zeros(6))
    assert Reason.ROBOT_STALE in sup.check(0.49, st, WrenchSample(0.49, 1, np.zeros(6)), None)
    found = run(sup, 0.5, 50, lambda t: wrench((2.0, 0.0, 0.0), bias=(6.0, 0, 0, 0, 0, 0) if t >= 0.52 else (0,) * 6),
                lambda t: None)
    assert first(found) == (None, None)
    # ... while the same step on a full window of history is a jump
    found = run(sup, 1.0, 50, lambda t: wrench((2.0, 0.0, 0.0), bias=(12.0, 0, 0, 0, 0, 0) if t >= 1.2 else
                                                (6.0, 0, 0, 0, 0, 0)), lambda t: None)
    assert first(found)[1] is Reason.WRIST_JUMP


def test_the_test_rests_while_another_fault_holds_the_latch():
    sup = SafetySupervisor(CFG, PERIOD)
    pos = [0.1, -0.45, 0.35]
    sup.limit_list([0.1, 0, 0, 0, 0, 0], pos, None, [Reason.WRIST_STALE])   # another fault latches
    assert sup.latched
    found = run(sup, 0.0, 100, lambda t: wrench((2.0, 0.0, 0.0), bias=(6.0, 0, 0, 0, 0, 0) if t >= 0.5 else (0,) * 6),
                lambda t: None)
    assert first(found) == (None, None) and sup.jump_candidates == 0
