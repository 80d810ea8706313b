"""The load cell's press check and its in-run cross-check against the wrist (issue 18 item 5), on synthetic
readings whose physics is written out here: the calibration F = gain (counts - offset) with the default
-0.0488 N per count (compression reads negative), a stuck cell that moves by at most one count under any
press (the seed's, SPEC §2), and the wrist sensor as the reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from powersteer.config import load_config
from powersteer.core.controller import Controller
from powersteer.core.frames import rotvec_to_matrix
from powersteer.core.types import ProbeSample, RobotState, WrenchSample
from powersteer.probe_check import PressCheck, ProbeFollowMonitor, axial_projector

CFG = load_config()
GAIN = CFG.devices.loadcell_gain_n_per_count       # N per count, negative
OFFSET = CFG.devices.loadcell_offset_counts
WRIST_HZ, CELL_HZ = 100.0, 50.0


def _press_run(judge: PressCheck, cell_counts, wrist_press_n: float, *, t_press: float = 1.0,
               t_end: float = 3.0, seed: int = 0):
    """Feed ``judge`` a hands-off baseline, then from ``t_press`` a press that the wrist feels as
    ``wrist_press_n`` along the probe axis (0.3 N noise); ``cell_counts(t, rng)`` is the cell's output."""
    rng = np.random.default_rng(seed)
    events = [(k / WRIST_HZ, "w") for k in range(int(t_end * WRIST_HZ))]
    events += [(k / CELL_HZ + 0.003, "p") for k in range(int(t_end * CELL_HZ))]
    for t, kind in sorted(events):
        if kind == "p":
            judge.probe(t, cell_counts(t, rng))
        else:
            f = (wrist_press_n if t >= t_press else 0.0) + 0.3 * rng.standard_normal()
            judge.wrist(t, 2.0 + f)   # any fixed zero: the baseline removes it
        if judge.verdict is not None:
            return judge.verdict, t
    return judge.verdict, t_end


def test_a_stuck_cell_under_a_10_n_press_is_reported_stuck():
    judge = PressCheck.from_config(CFG)
    assert judge.press_n == 10.0

    def stuck(t, rng):   # near the top of the ADC like the seed's; compression adds at most one bit
        return 860 + (1 if (t > 1.0 and rng.random() < 0.5) else 0)

    v, t_done = _press_run(judge, stuck, -10.5)
    assert v is not None and v.status == "stuck" and v.usable is False
    assert "stuck" in v.reason and ("moved by +0 counts" in v.reason or "moved by +1 counts" in v.reason)
    assert abs(v.observed_delta_counts) <= CFG.devices.loadcell_stuck_max_counts
    # a -10.5 N change should have moved a calibrated cell by +215 counts
    assert v.expected_delta_counts == pytest.approx(-10.5 / GAIN, rel=0.05)
    assert v.press_n == pytest.approx(-10.5, abs=0.2)
    # judged after the baseline (0.5 s) and the hold (0.5 s) under the press at 1.0 s
    assert 1.5 <= t_done < 1.6


def test_a_healthy_cell_passes_and_a_wrong_calibration_does_not():
    def healthy(t, rng):   # the calibration's own response: counts = offset + F / gain, plus one count of noise
        f = -10.5 if t >= 1.0 else 0.0
        return round(OFFSET + f / GAIN + rng.integers(-1, 2))

    v, _ = _press_run(PressCheck.from_config(CFG), healthy, -10.5)
    assert v.status == "ok" and v.usable is True, v.reason
    assert v.observed_delta_counts == pytest.approx(-10.5 / GAIN, abs=3)

    def half(t, rng):      # a cell with half the calibrated sensitivity: outside the 30 % tolerance
        f = -10.5 if t >= 1.0 else 0.0
        return round(OFFSET + 0.5 * f / GAIN)

    v, _ = _press_run(PressCheck.from_config(CFG), half, -10.5)
    assert v.status == "unusable" and "50 %" in v.reason, v.reason


def test_no_press_within_the_timeout():
    judge = PressCheck.from_config(CFG, timeout_s=1.0)
    v, t = _press_run(judge, lambda t, rng: 512, 0.0, t_end=5.0)
    assert v.status == "no_press" and v.usable is None and "within 1 s" in v.reason
    assert 1.5 <= t < 1.52   # baseline 0.5 s + timeout 1 s
    # a press too short for the hold goes back to waiting rather than judging
    judge = PressCheck.from_config(CFG, timeout_s=10.0)
    for k in range(300):
        t = k / WRIST_HZ
        if k % 2 == 0:
            judge.probe(t, 512)
        judge.wrist(t, -12.0 if 100 <= k < 110 else 0.0)
    assert judge.verdict is None and judge.phase == "waiting"


def test_the_wrist_axis_projection_reads_a_contact_as_compression():
    """A contact pushes the tool up (+z base at home); the cell's axis points down at home (frames.loadcell_zyx_rad
    (0, pi, 0)), and compression reads negative: the projection of the wrist's reading must be -|F|."""
    from powersteer.core.frames import SensorMount

    home = CFG.robot.home_tcp_pose
    wm = SensorMount.from_config(CFG.frames, "wrist", home)
    f_sensor = wm.base_R_sensor_home.T @ np.array([0.0, 0.0, 7.0])
    assert axial_projector(CFG)(f_sensor) == pytest.approx(-7.0, abs=1e-9)
    # a sideways force has no axial part
    assert axial_projector(CFG)(wm.base_R_sensor_home.T @ np.array([5.0, 0.0, 0.0])) == pytest.approx(0, abs=1e-9)


def test_the_monitor_fires_within_its_bound_when_the_cell_stops_following():
    m = ProbeFollowMonitor.from_config(CFG)
    window = CFG.safety.probe_follow_s
    fired = []
    for k in range(int(3.0 * WRIST_HZ)):
        t = k / WRIST_HZ
        wrist = -8.0                                  # hands off in contact, 8 N along the probe axis
        probe = -8.0 * 0.95 if t < 1.0 else -0.05     # follows, then stuck from t = 1 s
        msg = m.step(t, wrist, probe, hands_off=True)
        if msg:
            fired.append((t, msg))
    assert len(fired) == 1, fired                     # once per episode
    t_fire, msg = fired[0]
    assert window <= t_fire - 1.0 <= window + 1.0 / WRIST_HZ
    assert "does not respond" in msg and "-8.0 N" in msg
    # it follows again -> a new episode may be reported; a hand on the tool, or no contact, is never judged
    assert m.step(3.0, -8.0, -8.0, True) is None and not m.reported
    for k in range(100):
        assert m.step(3.0 + k / WRIST_HZ, -8.0, 0.0, hands_off=False) is None
        assert m.step(4.0 + k / WRIST_HZ, -2.0, 0.0, hands_off=True) is None   # below probe_follow_contact_n


def _controller_wrist(ctl: Controller, t: float, seq: int, f_base, at_tcp_lever):
    """A raw wrist sample at home: the tool's weight as the gravity model expects it, plus a force ``f_base``
    acting at the point ``at_tcp_lever`` (TCP frame) of the tool."""
    pose = np.asarray(CFG.robot.home_tcp_pose, dtype=float)
    R_tcp = rotvec_to_matrix(pose[3:6])
    R = ctl.wrist_mount.base_R_sensor(R_tcp)
    weight = -ctl.gravity.compensate(np.zeros(6), R)            # what the sensor reads hands off, in air
    origin = np.asarray(CFG.frames.wrist_origin_tcp_m)
    r_base = R_tcp @ (np.asarray(at_tcp_lever) - origin)         # sensor origin -> point of action
    f = np.asarray(f_base, dtype=float)
    w_base = np.concatenate([f, np.cross(r_base, f)])
    raw = weight + np.concatenate([R.T @ w_base[:3], R.T @ w_base[3:]])
    return WrenchSample(t=t, seq=seq, wrench_sensor=raw), RobotState(t=t, tcp_pose=pose, tcp_twist=np.zeros(6))


@pytest.mark.parametrize("where, expect_report", [("tip", True), ("grip", False)])
def test_observe_takes_hands_off_from_where_the_force_acts(where, expect_report):
    """Without a hand-presence signal, hands off = the wrist wrench acts at the probe tip: a contact at the TCP
    with a stuck cell is reported; the same 8 N pushed by a hand at the grip point (3 cm off the axis: 0.24 N·m
    about the TCP) is not judged."""
    ctl = Controller(CFG.controller_params(), probe_sensor="loadcell")
    assert ctl.hands_off is None
    m = ProbeFollowMonitor.from_config(CFG)
    point = (0.0, 0.0, 0.0) if where == "tip" else CFG.frames.grip_point_tcp_m
    ctl.last_probe_unfiltered_base = np.zeros(3)                 # the stuck cell reads nothing
    msgs = []
    for k in range(50):
        t = k / WRIST_HZ
        s, st = _controller_wrist(ctl, t, k, (0.0, 0.0, 8.0), point)
        msg = m.observe(t, ctl, st, s)
        assert m.observe(t, ctl, st, s) is None                  # the same sample again: nothing new
        if msg:
            msgs.append(t)
    assert bool(msgs) is expect_report
    if expect_report:
        assert msgs[0] == pytest.approx(CFG.safety.probe_follow_s, abs=1.5 / WRIST_HZ)
    # a healthy cell: the probe shows the contact -> never reported
    ctl2 = Controller(CFG.controller_params(), probe_sensor="loadcell")
    m2 = ProbeFollowMonitor.from_config(CFG)
    for k in range(50):
        t = k / WRIST_HZ
        s, st = _controller_wrist(ctl2, t, k, (0.0, 0.0, 8.0), point)
        ctl2.ingest_probe(ProbeSample(t=t, seq=k, force_sensor=np.array([0.0, 0.0, -8.0])),
                          rotvec_to_matrix(np.asarray(CFG.robot.home_tcp_pose)[3:6]))
        assert m2.observe(t, ctl2, st, s) is None
    assert math.isclose(float(ctl2.last_probe_unfiltered_base[2]), 8.0, abs_tol=1e-9)


class _Bench:
    """A robot over a sprung surface and its two sensors, synthetic: the TCP moves at the commanded speed on the
    bench's own clock, which each robot_state() advances by one control period (so the result does not depend on
    the host's load), the surface ``gap_m`` below the start pushes back with ``k_n_per_m`` times the indentation,
    the wrist reads that force in its own frame (plus the tool's constant weight) and the cell reads it along its axis
    through the calibration (``stuck``: a constant count near the top of the ADC)."""

    def __init__(self, gap_m: float, k_n_per_m: float = 3000.0, stuck: bool = False) -> None:
        from powersteer.core.frames import SensorMount

        self.now = 0.0
        self.pose = np.asarray(CFG.robot.home_tcp_pose, dtype=float).copy()
        self.start_z = float(self.pose[2])
        self.v = np.zeros(3)
        self.min_z = self.start_z
        self.gap, self.k, self.stuck = gap_m, k_n_per_m, stuck
        self.wm = SensorMount.from_config(CFG.frames, "wrist", CFG.robot.home_tcp_pose)
        self.seq = 0
        self.moves: list[list[float]] = []
        self.max_force_n = 0.0
        self.wrist, self.probe = self._Reader(self, "w"), self._Reader(self, "p")

    class _Reader:
        def __init__(self, bench, kind):
            self.b, self.kind, self.t_next = bench, kind, None

        def poll(self):
            b, now = self.b, self.b.now
            hz = WRIST_HZ if self.kind == "w" else CELL_HZ
            if self.t_next is None:
                self.t_next = now
            out = []
            while self.t_next <= now:
                b.seq += 1
                f = b.force_n()
                if self.kind == "w":
                    fs = b.wm.base_R_sensor_home.T @ np.array([0.0, 0.0, f]) + np.array([0.3, -0.2, -4.7])
                    out.append(WrenchSample(t=self.t_next, seq=b.seq, wrench_sensor=np.concatenate([fs, np.zeros(3)])))
                else:
                    c = 860 if b.stuck else round(OFFSET + (-f) / GAIN)
                    out.append(ProbeSample(t=self.t_next, seq=b.seq,
                                           force_sensor=np.array([0.0, 0.0, GAIN * (c - OFFSET)])))
                self.t_next += 1.0 / hz
            return out

    def _integrate(self):
        dt = CFG.control.period_s
        self.now += dt
        self.pose[:3] += self.v * dt
        self.min_z = min(self.min_z, float(self.pose[2]))
        self.max_force_n = max(self.max_force_n, self.force_n())

    def force_n(self) -> float:
        return self.k * max(0.0, (self.start_z - self.gap) - self.pose[2])

    def robot_state(self):
        self._integrate()
        return RobotState(t=self.now, tcp_pose=self.pose.copy(), tcp_twist=np.r_[self.v, 0, 0, 0])

    def speedl(self, twist, accel):
        self.v = np.asarray(twist[:3], dtype=float)

    def speed_stop(self, decel):
        self.v = np.zeros(3)

    def movel(self, pose, speed, accel):
        self.v = np.zeros(3)
        self.moves.append(list(pose))
        self.pose = np.asarray(pose, dtype=float).copy()


FAST_CFG = load_config(None, ["run.probe_press_speed_mps=0.05", "run.probe_press_travel_m=0.03",
                              "run.probe_press_baseline_s=0.2", "run.probe_press_hold_s=0.2"])


@pytest.mark.parametrize("stuck", [False, True])
def test_the_robot_press_stops_at_the_press_force_and_returns(stuck):
    """The guarded descent along the tool's z (down at home) stops once the wrist feels the press, holds, and
    moves back to the start pose; the verdict follows the cell."""
    from powersteer.probe_check import robot_press

    b = _Bench(gap_m=0.01, stuck=stuck)
    said = []
    v = robot_press(FAST_CFG, b, b.wrist, b.probe, say=said.append)
    assert v.status == ("stuck" if stuck else "ok"), v.reason
    # the stop: 10 N at 3000 N/m is 3.3 mm into the surface; the wrist reading that shows it comes at most one
    # wrist period (10 ms: 0.5 mm, 1.5 N at 5 cm/s) plus a control period after the force was reached
    assert FAST_CFG.run.probe_press_force_n <= b.max_force_n < FAST_CFG.run.probe_press_force_n + 2.0
    assert v.press_n == pytest.approx(-b.max_force_n, abs=1.5)
    assert b.moves == [list(np.asarray(CFG.robot.home_tcp_pose, dtype=float))]   # back to where it started
    assert any(m.startswith("probe check: pressed after 1") for m in said), said   # 10 mm gap + ~3 mm


def test_nothing_under_the_probe_is_no_press_and_the_start_up_step_refuses_only_a_bad_cell():
    from powersteer.probe_check import ProbeCheckRefused, robot_press, startup_probe_check

    b = _Bench(gap_m=0.5)
    v = robot_press(FAST_CFG, b, b.wrist, b.probe, say=lambda m: None)
    assert v.status == "no_press" and "3.0 cm down" in v.reason and "is there a surface" in v.reason
    assert 0.03 <= b.start_z - b.min_z < 0.0302 and b.moves   # it went the whole travel, then back

    def step(cell_stuck: bool, mode: str, gap: float = 0.01):
        cfg = load_config(None, [f"run.probe_check={mode}", "run.probe_press_speed_mps=0.05",
                                 "run.probe_press_travel_m=0.03", "run.probe_press_baseline_s=0.2",
                                 "run.probe_press_hold_s=0.2"])
        bb = _Bench(gap_m=gap, stuck=cell_stuck)
        said, events = [], []
        v = startup_probe_check(cfg, bb, bb.wrist, bb.probe, say=said.append, event=events.append,
                                check_stop=lambda: None, dry_run=False)
        return v, said, events

    with pytest.raises(ProbeCheckRefused, match=r"^probe check: loadcell unusable: stuck.*does not arm"):
        step(True, "refuse")
    v, said, events = step(True, "warn")
    assert v.status == "stuck" and said[-1].startswith("WARNING probe check: loadcell unusable: stuck")
    assert events == [f"probe check: stuck: {v.reason}"]
    v, said, _ = step(False, "refuse")
    assert v.status == "ok" and said[-1].startswith("probe check ok: loadcell responds as calibrated")
    v, said, _ = step(True, "refuse", gap=0.5)      # nothing under it: not judged, a warning, no refusal
    assert v.status == "no_press" and said[-1].startswith("warning: load cell not checked")
    v, said, _ = step(True, "off")
    assert v is None and said == []
