"""FaultWorld on a scripted world: each fault changes exactly what it claims, switched by time, by call and by hand;
and the safety supervisor's checks that the fault matrix added (saturation, frozen streams, no spurious reason)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from powersteer.config import load_config
from powersteer.core.safety import SafetySupervisor
from powersteer.core.types import ProbeSample, Reason, RobotState, WrenchSample
from powersteer.faults import FAULT_KINDS, Fault, FaultWorld

CFG = load_config()


class Scripted:
    """100 Hz wrist, 50 Hz probe, robot state every 2 ms cycle; records the commands it gets."""

    def __init__(self):
        self.t = 0.0
        self.k = 0
        self.commands: list[tuple] = []

    def tick(self):
        self.k += 1
        self.t = self.k * 0.002

    def robot_state(self):
        return RobotState(self.t, np.array([0.1, -0.4, 0.3, math.pi, 0, 0]), np.array([0.1, 0, 0, 0, 0, 0]))

    def poll_wrist(self):
        if self.k % 5:
            return []
        return [WrenchSample(self.t, self.k // 5, np.array([1.0 + self.k, -2.0, 3.0, 0.1, -0.2, 0.3]))]

    def poll_probe(self):
        if self.k % 10:
            return []
        return [ProbeSample(self.t, self.k // 10, np.array([0.5, -1.0, 4.0 + self.k]))]

    def speedl(self, twist, accel):
        self.commands.append(("speedl", tuple(twist)))
        return True

    def speed_stop(self, decel):
        self.commands.append(("speed_stop", decel))
        return True


def cycle(fw, inner):
    inner.tick()
    st = fw.robot_state()
    return st, fw.poll_wrist(), fw.poll_probe()


def run(faults, n=60):
    inner = Scripted()
    fw = FaultWorld(inner, CFG, faults, clock=lambda: inner.t)
    out = [cycle(fw, inner) for _ in range(n)]
    return inner, fw, out


def test_bad_fault_specs_are_refused_with_the_fix():
    with pytest.raises(ValueError, match="choose one of"):
        Fault("melt", "wrist")
    with pytest.raises(ValueError, match="applies to probe"):
        Fault("disagree", "wrist")
    with pytest.raises(ValueError, match="start_s or start_call"):
        Fault("nan", "wrist", start_s=1.0, start_call=3)
    with pytest.raises(ValueError, match="seconds >= 0"):
        Fault("nan", "wrist", start_s=-1.0)
    assert set(FAULT_KINDS) >= {"dropout", "stale", "frozen", "nan", "inf", "saturation", "bias_jump", "delay",
                                "disagree", "protective_stop", "estop", "rtde_stall"}


def test_dropout_by_time_drops_exactly_the_window():
    _inner, fw, out = run([Fault("dropout", "wrist", start_s=0.05, duration_s=0.04)])
    times = [s.t for _, w, _ in out for s in w]
    assert times == pytest.approx([0.01 * i for i in range(1, 13) if not (0.05 <= 0.01 * i < 0.09)])
    assert [text for _, _, text in fw.history] == ["fault on: wrist dropout", "fault off: wrist dropout"]


def test_by_call_and_by_hand():
    inner = Scripted()
    fw = FaultWorld(inner, CFG, [Fault("nan", "probe", start_call=10, calls=10)], clock=lambda: inner.t)
    got = [cycle(fw, inner)[2] for _ in range(40)]
    nan_k = [k for k, p in enumerate(got) if p and np.isnan(p[0].force_sensor).all()]
    fine_k = [k for k, p in enumerate(got) if p and np.isfinite(p[0].force_sensor).all()]
    assert nan_k == [19] and 9 in fine_k and 29 in fine_k  # calls 10..19 (k is the call index; probe every 10th)
    fw.inject(Fault("inf", "wrist"))
    w = [cycle(fw, inner)[1] for _ in range(5)]
    assert np.isinf([s.wrench_sensor for x in w for s in x]).all()
    assert fw.clear("inf") == 1
    w = [cycle(fw, inner)[1] for _ in range(5)]
    assert np.isfinite([s.wrench_sensor for x in w for s in x]).all()


def test_stale_frozen_bias_saturation_disagree_values():
    onset = 0.05
    _i, _f, clean = run([])
    cw = [s for _, w, _ in clean for s in w]
    cp = [s for _, _, p in clean for s in p]
    last_w = [s for s in cw if s.t < onset][-1]
    for kind, check in (
        ("stale", lambda s, c: s.t == last_w.t and np.array_equal(s.wrench_sensor, c.wrench_sensor)),
        ("frozen", lambda s, c: s.t == c.t and s.seq == c.seq
         and np.array_equal(s.wrench_sensor, last_w.wrench_sensor)),
        ("bias_jump", lambda s, c: np.allclose(s.wrench_sensor - c.wrench_sensor, CFG.faults.wrist_bias_jump)),
        ("saturation", lambda s, c: np.array_equal(
            s.wrench_sensor, np.sign(last_w.wrench_sensor) * [150, 150, 150, 15, 15, 15])),
    ):
        _i, _f, out = run([Fault(kind, "wrist", start_s=onset)])
        fw_ = [s for _, w, _ in out for s in w]
        assert len(fw_) == len(cw)
        after = [(s, c) for s, c in zip(fw_, cw, strict=True) if c.t >= onset]
        assert after and all(check(s, c) for s, c in after), kind
        assert all(np.array_equal(s.wrench_sensor, c.wrench_sensor) for s, c in zip(fw_, cw, strict=True)
                   if c.t < onset)
    _i, _f, out = run([Fault("disagree", "probe", start_s=onset)])
    fp = [s for _, _, p in out for s in p]
    for s, c in zip(fp, cp, strict=True):
        want = c.force_sensor * (CFG.faults.disagree_gain if c.t >= onset else 1.0)
        assert np.allclose(s.force_sensor, want)


def test_delay_holds_back_and_restamps_then_flushes_in_order():
    d = CFG.faults.delay_s
    _i, fw, out = run([Fault("delay", "wrist", start_s=0.05, duration_s=0.1)], n=100)
    got = [(s.t, s.seq) for _, w, _ in out for s in w]
    seqs = [q for _, q in got]
    assert seqs == sorted(seqs) and seqs == list(range(1, 21))  # nothing lost, nothing reordered
    # a sample that arrived during the fault at t reaches the loop at t + delay (stamped then)
    delayed = {q: t for t, q in got if 6 <= q <= 9}
    assert delayed[6] == pytest.approx(0.06 + d)
    # the gap at the onset is the delay (the stale check sees it)
    ts = [t for t, _ in got]
    assert max(np.diff(ts)) == pytest.approx(d + 0.01, abs=0.0021)


def test_robot_faults():
    inner, fw, out = run([Fault("protective_stop", "robot", start_s=0.02, duration_s=0.02)], n=30)
    st = [o[0] for o in out]
    stopped = [s.running for s in st]
    assert stopped.count(False) == 10 and st[12].status == "protective stop (injected)"
    assert inner.commands == [("speed_stop", CFG.safety.stop_decel_mps2)]  # once, at the onset
    assert fw.speedl([0.1, 0, 0, 0, 0, 0], 1.0) is True and inner.commands[-1][0] == "speedl"
    inner, fw, out = run([Fault("estop", "robot", start_call=5)], n=10)
    assert fw.speedl([0.1, 0, 0, 0, 0, 0], 1.0) is False  # refused while stopped
    inner, fw, out = run([Fault("rtde_stall", "robot", start_call=5)], n=20)
    assert all(o[0] is out[4][0] for o in out[5:])  # the same old state object
    inner, fw, out = run([Fault("nan", "robot", start_call=5)], n=8)
    assert np.isnan(out[6][0].tcp_pose).all() and np.isfinite(out[3][0].tcp_pose).all()


def test_passes_everything_else_through():
    inner = Scripted()
    fw = FaultWorld(inner, CFG, clock=lambda: inner.t)
    inner.extra = 42
    assert fw.extra == 42 and fw.k == 0


# ---------------------------------------------------------------- the supervisor's checks added for issue 8
def _state(t, v=0.1):
    return RobotState(t, np.array([0.1, -0.4, 0.3, math.pi, 0, 0]), np.array([v, 0, 0, 0, 0, 0]))


def test_saturated_axis_is_a_latched_fault_at_once():
    sup = SafetySupervisor(CFG.safety, CFG.control.period_s)
    w_ok = WrenchSample(0.0, 0, np.array([149.99, 0, 0, 0, 0, 0]))
    assert Reason.SENSOR_SATURATED not in sup.check(0.0, _state(0.0), w_ok, None)
    for w, p in (([150.0, 0, 0, 0, 0, 0], [0, 0, 0]), ([0, 0, 0, 0, -15.0, 0], [0, 0, 0]),
                 ([1, 0, 0, 0, 0, 0], [0, 0, -25.0])):
        sup = SafetySupervisor(CFG.safety, CFG.control.period_s)
        found = sup.check(0.001, _state(0.0), WrenchSample(0.0, 1, np.array(w, float)),
                          ProbeSample(0.0, 1, np.array(p, float)))
        assert Reason.SENSOR_SATURATED in found
        cmd, reasons = sup.limit(np.zeros(6), [0.1, -0.4, 0.3], None, found)
        assert sup.latched and Reason.FAULT_STOP in reasons


def test_frozen_wrist_stream_while_moving_is_stale_after_frozen_samples():
    n = CFG.safety.frozen_samples
    assert n >= 1
    for v, expect in ((0.1, True), (0.0, False)):
        sup = SafetySupervisor(CFG.safety, CFG.control.period_s)
        stale_at = None
        for k in range(10):
            t = 0.01 * k
            found = sup.check(t, _state(t, v), WrenchSample(t, k, np.array([1.0, 2, 3, 0, 0, 0])), None)
            if Reason.WRIST_STALE in found and stale_at is None:
                stale_at = k
        # readings 0..n-1 repeat the first n times by sample n
        assert (stale_at == n) if expect else (stale_at is None)


def test_frozen_probe_check_is_off_for_a_load_cell_and_on_for_the_variense():
    """A 10-bit single-axis load cell repeats its count in air while the robot moves: not a frozen stream. The
    Variense's three float axes repeating are one (PROBE_STALE after safety.frozen_samples readings)."""
    from powersteer.config import Config
    from powersteer.core.controller import Controller

    n = CFG.safety.frozen_samples
    for sensor, expect in (("variense", n), ("loadcell", None)):
        sup = Controller(Config().controller_params(), probe_sensor=sensor).safety
        stale_at = None
        for k in range(10):
            t = 0.02 * k
            w = WrenchSample(t, k, np.array([1.0, 2, 3, 0, 0, 0]) + 0.01 * k)   # a live wrist stream
            found = sup.check(t, _state(t, 0.1), w, ProbeSample(t, k, np.array([0.0, 0.0, -0.05])))
            if Reason.PROBE_STALE in found and stale_at is None:
                stale_at = k
        assert stale_at == expect, sensor
    cfg = Config()
    cfg.safety.frozen_check_loadcell = True
    assert Controller(cfg.controller_params(), probe_sensor="loadcell").safety._probe_frozen is True
    with pytest.raises(ValueError, match="probe_sensor 'fse103' must be one of variense, loadcell"):
        Controller(Config().controller_params(), probe_sensor="fse103")


def test_nan_input_does_not_also_claim_a_stale_robot():
    sup = SafetySupervisor(CFG.safety, CFG.control.period_s)
    found = sup.check(0.0, _state(0.0), WrenchSample(0.0, 0, np.array([math.nan, 0, 0, 0, 0, 0])), None)
    _cmd, reasons = sup.limit(np.zeros(6), None, None, found)
    assert Reason.NAN_INPUT in reasons and Reason.ROBOT_STALE not in reasons
    _cmd, reasons = sup.limit(np.zeros(6), None, None, ())
    assert Reason.ROBOT_STALE in reasons
