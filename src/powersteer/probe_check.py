"""Does the load cell respond? The press check and the in-run cross-check against the wrist sensor (issue 18).

The seed's load cell was saturated: at rest it read a plausible count, but compression moved it by one ADC bit
(SPEC §2). Nothing at rest shows that; a known load does. The wrist sensor is the reference: with the hand off
the tool, a force on the probe tip reaches the wrist through the tool, so both sensors must see the same force
along the probe axis.

* :class:`PressCheck` judges one press: stepped with the wrist's force along the probe axis (N) and the cell's
  readings (ADC counts or the reader's samples) as they arrive, it averages a hands-off baseline
  (``run.probe_press_baseline_s``), waits for a press of ``run.probe_press_force_n`` on the wrist, collects
  ``run.probe_press_hold_s`` of readings under it and gives a :class:`PressVerdict` through
  :meth:`~powersteer.devices.loadcell.LoadCellHealth.check_response`: ``ok``, ``stuck`` (the output moved by at
  most ``devices.loadcell_stuck_max_counts`` under the press), ``unusable`` (pinned, or a response outside the
  calibration's tolerance) or ``no_press`` (none seen within the time-out or the press's travel).
* :func:`robot_press` makes the press with the robot: a guarded descent along the probe axis at
  ``run.probe_press_speed_mps`` onto the surface below (a phantom, foam), stopped when the wrist feels the press
  force or after ``run.probe_press_travel_m``; a hold; back to the start pose. :func:`operator_press` waits for a
  press by hand instead (a palm on the probe's face, not on the handle). Both read the sensors' readers directly
  and need no controller; the wrist's axial force comes from the two sensors' mounts (:func:`axial_projector`).
* :class:`ProbeFollowMonitor` watches a run: while the hand is off the tool and the wrist feels a contact
  (at least ``safety.probe_follow_contact_n`` along the probe axis), the probe sensor must show at least
  ``safety.probe_follow_ratio`` of it; one that does not for ``safety.probe_follow_s`` is reported once (until
  it follows again). :meth:`ProbeFollowMonitor.observe` takes these from a
  :class:`~powersteer.core.controller.Controller`: hands off is its ``hands_off`` signal when one is wired,
  else the wrist wrench acting at the probe tip (moment about the TCP below ``safety.probe_follow_tip_moment_nm``).

Everything here is world-agnostic: plain numbers, readers with ``poll()``, and a robot with ``robot_state()``,
``speedl``, ``speed_stop`` and ``movel`` (:class:`~powersteer.devices.ur.URRobot`). Import this module before the
robot connects: once its watchdog runs, a first import inside the press (0.5 s on a loaded host) stops it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from powersteer.config import Config
from powersteer.core.frames import SensorMount, pose_to_matrix, rotvec_to_matrix
from powersteer.core.types import ProbeSample
from powersteer.devices.errors import DeviceError
from powersteer.devices.loadcell import LoadCellHealth, LoadCellVerdict
from powersteer.loop import CollectorFreeze

__all__ = ["PressCheck", "PressVerdict", "ProbeFollowMonitor", "axial_projector", "robot_press", "operator_press",
           "startup_probe_check", "ProbeCheckRefused"]


@dataclass(frozen=True)
class PressVerdict:
    """The press check's result. ``status``: "ok", "stuck", "unusable" or "no_press"; ``reason``: the operator's
    sentence; ``press_n``: the median press the wrist felt along the probe axis (N, None without a press)."""

    status: str
    reason: str
    press_n: float | None = None
    observed_delta_counts: float | None = None
    expected_delta_counts: float | None = None
    baseline_counts: float | None = None
    samples: dict[str, int] = field(default_factory=dict)

    @property
    def usable(self) -> bool | None:
        """True (ok), False (stuck / unusable), None (not judged: no press)."""
        return None if self.status == "no_press" else self.status == "ok"

    def as_dict(self) -> dict[str, Any]:
        return {"status": self.status, "usable": self.usable, "reason": self.reason, "press_n": self.press_n,
                "observed_delta_counts": self.observed_delta_counts,
                "expected_delta_counts": self.expected_delta_counts, "baseline_counts": self.baseline_counts,
                "samples": dict(self.samples)}


class PressCheck:
    """One press, judged (see the module docstring). Call :meth:`wrist` and :meth:`probe` with each sensor's
    readings in time order; :attr:`verdict` is set once judged (and :meth:`timeout` gives ``no_press``).

    ``press_n`` is the press the wrist must feel (its change from the baseline along the probe axis, either
    sign); the press ends early (back to waiting) when it falls below half of that before the hold is over.
    """

    def __init__(self, health: LoadCellHealth, *, press_n: float, baseline_s: float, hold_s: float,
                 timeout_s: float = math.inf) -> None:
        if not (press_n > 0 and baseline_s > 0 and hold_s > 0 and timeout_s > 0):
            raise ValueError("PressCheck: press_n, baseline_s, hold_s and timeout_s must be positive")
        self.health = health
        self.press_n = float(press_n)
        self.baseline_s = float(baseline_s)
        self.hold_s = float(hold_s)
        self.timeout_s = float(timeout_s)
        self.phase = "baseline"       # baseline -> waiting -> pressed -> done
        self.verdict: PressVerdict | None = None
        self._t0: float | None = None
        self._t_wait: float | None = None
        self._t_press: float | None = None
        self._base_w: list[float] = []
        self._base_c: list[float] = []
        self._press_w: list[float] = []
        self._press_c: list[float] = []
        self.w0: float | None = None   # the baseline's median wrist axial force
        self.last_delta_n = 0.0        # the newest wrist reading's change from the baseline

    @classmethod
    def from_config(cls, cfg: Config, *, timeout_s: float | None = None) -> PressCheck:
        r = cfg.run
        return cls(LoadCellHealth.from_config(cfg.devices), press_n=r.probe_press_force_n,
                   baseline_s=r.probe_press_baseline_s, hold_s=r.probe_press_hold_s,
                   timeout_s=r.probe_press_timeout_s if timeout_s is None else timeout_s)

    @property
    def pressed(self) -> bool:
        """The wrist feels the press (the hold is running or over)."""
        if self.verdict is not None:
            return self.verdict.status != "no_press"
        return self.phase == "pressed"

    def _counts(self, reading: Any) -> float | None:
        if isinstance(reading, ProbeSample):
            c = self.health.counts([reading])
            return float(c[0]) if c.size else None
        x = float(reading)
        return x if math.isfinite(x) else None

    def probe(self, t: float, reading: Any) -> None:
        """One load-cell reading (ADC counts, or the reader's :class:`ProbeSample`) at time ``t`` (s)."""
        c = self._counts(reading)
        if c is None or self.verdict is not None:
            return
        if self.phase == "baseline":
            self._base_c.append(c)
        elif self.phase == "pressed":
            self._press_c.append(c)

    def wrist(self, t: float, axial_n: float) -> PressVerdict | None:
        """One wrist reading: its force along the probe axis (N, any fixed zero) at time ``t`` (s)."""
        if self.verdict is not None or not math.isfinite(axial_n):
            return self.verdict
        if self._t0 is None:
            self._t0 = t
        if self.phase == "baseline":
            self._base_w.append(axial_n)
            if t - self._t0 >= self.baseline_s and len(self._base_w) >= 3 and len(self._base_c) >= 3:
                self.w0 = float(np.median(self._base_w))
                self.phase, self._t_wait = "waiting", t
            return None
        d = self.last_delta_n = axial_n - self.w0
        if self.phase == "waiting":
            if abs(d) >= self.press_n:
                self.phase, self._t_press = "pressed", t
                self._press_w, self._press_c = [d], []
            elif t - self._t_wait >= self.timeout_s:
                return self.timeout(f"no press of {self.press_n:g} N seen on the wrist sensor within "
                                    f"{self.timeout_s:g} s")
            return None
        # pressed
        if abs(d) < 0.5 * self.press_n:
            self.phase, self._t_wait = "waiting", t   # let go too early: wait for the next press
            return None
        self._press_w.append(d)
        if t - self._t_press >= self.hold_s and len(self._press_c) >= 3:
            self.verdict = self._judge()
            self.phase = "done"
        return self.verdict

    def timeout(self, why: str) -> PressVerdict:
        """End without a press (``why``: what happened); the verdict is ``no_press``."""
        if self.verdict is None:
            self.verdict = PressVerdict("no_press", f"load cell not checked: {why}; the press check needs the "
                                        "probe pressed (hand off the handle) to judge the cell",
                                        samples=self._sample_counts())
            self.phase = "done"
        return self.verdict

    def _sample_counts(self) -> dict[str, int]:
        return {"baseline_wrist": len(self._base_w), "baseline_probe": len(self._base_c),
                "press_wrist": len(self._press_w), "press_probe": len(self._press_c)}

    def _judge(self) -> PressVerdict:
        press = float(np.median(self._press_w))
        base_c = float(np.median(self._base_c))
        try:
            v: LoadCellVerdict = self.health.check_response(self._base_c, self._press_c, press)
        except ValueError as exc:
            return PressVerdict("no_press", f"load cell not checked: {exc}", press, baseline_counts=base_c,
                                samples=self._sample_counts())
        obs = v.observed_delta_counts
        if v.usable:
            status = "ok"
        elif obs is not None and abs(obs) <= self.health.stuck_max_counts:
            status = "stuck"
        else:
            status = "unusable"
        reason = f"{v.reason} (press {press:+.1f} N along the probe axis on the wrist sensor, baseline " \
                 f"{base_c:.0f} counts)"
        return PressVerdict(status, reason, press, obs, v.expected_delta_counts, base_c, self._sample_counts())


def axial_projector(cfg: Config, probe_sensor: str = "loadcell") -> Callable[[Any], float]:
    """``f(wrist_force_sensor) -> N``: the wrist sensor's force (its own frame, 3 values) along the probe
    sensor's axis (z of the load cell's frame), from the two mounts (``frames.*_zyx_rad``). Fixed to the tool, so
    valid at any orientation for a force change at that orientation."""
    home = cfg.robot.home_tcp_pose
    key = "loadcell" if probe_sensor == "loadcell" else "probe"
    wm = SensorMount.from_config(cfg.frames, "wrist", home)
    pm = SensorMount.from_config(cfg.frames, key, home)
    # the cell's axis in the wrist sensor's frame: wrist_R_cell[:, 2]
    axis = (wm.tcp_R_sensor.T @ pm.tcp_R_sensor)[:, 2]
    ax, ay, az = (float(a) for a in axis)

    def project(f: Any) -> float:
        return ax * float(f[0]) + ay * float(f[1]) + az * float(f[2])

    return project


# ---------------------------------------------------------------------- making the press
def _feed(judge: PressCheck, wrist: Any, probe: Any, project: Callable[[Any], float]) -> None:
    """Poll both readers and hand their new readings to ``judge`` in time order."""
    items = [(s.t, 1, s) for s in probe.poll()] + [(s.t, 0, s) for s in wrist.poll()]
    items.sort(key=lambda x: (x[0], x[1]))
    for t, kind, s in items:
        if kind == 1:
            judge.probe(t, s)
        else:
            judge.wrist(t, project(s.wrench_sensor[:3]))


def operator_press(cfg: Config, wrist: Any, probe: Any, *, say: Callable[[str], None],
                   check_stop: Callable[[], None] = lambda: None, judge: PressCheck | None = None,
                   period_s: float = 0.01) -> PressVerdict:
    """The press by hand: hands-off baseline, then wait up to ``run.probe_press_timeout_s`` for the operator to
    press the probe's face (not the handle) to ``run.probe_press_force_n`` and hold it for
    ``run.probe_press_hold_s``. ``wrist``/``probe``: started readers."""
    judge = judge or PressCheck.from_config(cfg)
    project = axial_projector(cfg)
    r = cfg.run
    say(f"probe check: hands off the tool for {r.probe_press_baseline_s:g} s")
    asked = False
    while judge.verdict is None:
        check_stop()
        _feed(judge, wrist, probe, project)
        if judge.phase == "waiting" and not asked:
            say(f"probe check: now press the probe's face (not the handle) with about {r.probe_press_force_n:g} N "
                f"(run.probe_press_force_n) and hold it; waiting up to {judge.timeout_s:g} s")
            asked = True
        time.sleep(period_s)
    return judge.verdict


def robot_press(cfg: Config, robot: Any, wrist: Any, probe: Any, *, say: Callable[[str], None],
                check_stop: Callable[[], None] = lambda: None, judge: PressCheck | None = None) -> PressVerdict:
    """The press by the robot (see the module docstring). Starts where the robot is (the probe pointing at the
    surface), returns there with moveL at ``run.home_speed_mps``. A ``speedl`` every ``control.period_s`` (as
    the run's loop) keeps the robot's watchdog fed. The descent stops when the wrist's change along the probe
    axis reaches ``run.probe_press_force_n``, or its norm 1.5 times that (a knock from the side), or after
    ``run.probe_press_travel_m``."""
    r, period = cfg.run, cfg.control.period_s
    judge = judge or PressCheck.from_config(cfg, timeout_s=math.inf)
    project = axial_projector(cfg)
    st = robot.robot_state()
    start = [float(x) for x in st.tcp_pose]
    R, p0 = pose_to_matrix(start)
    down = R[:, 2]  # the tool's z: the probe's pointing direction
    twist = [float(x) for x in r.probe_press_speed_mps * down] + [0.0, 0.0, 0.0]
    zero = [0.0] * 6
    accel = cfg.safety.max_linear_accel_mps2
    f_base: np.ndarray | None = None
    say(f"probe check: hands off the tool; pressing the probe on the surface below (at "
        f"{r.probe_press_speed_mps * 1e3:g} mm/s, until the wrist feels {r.probe_press_force_n:g} N, at most "
        f"{r.probe_press_travel_m * 1e2:g} cm down)")
    moved = False
    collector = CollectorFreeze()   # a full collection can outlast the robot's 0.1 s RTDE watchdog (see there)
    collector.freeze()
    try:
        phase = "baseline"
        while judge.verdict is None:
            check_stop()
            t_next = time.monotonic() + period
            w_new = wrist.poll()
            p_new = probe.poll()
            for s in sorted(p_new, key=lambda s: s.t):
                judge.probe(s.t, s)
            for s in sorted(w_new, key=lambda s: s.t):
                judge.wrist(s.t, project(s.wrench_sensor[:3]))
                if phase == "descend":
                    if f_base is None:
                        f_base = np.asarray(s.wrench_sensor[:3], dtype=float)
                    if float(np.linalg.norm(np.asarray(s.wrench_sensor[:3]) - f_base)) >= 1.5 * r.probe_press_force_n:
                        judge.timeout(f"the wrist felt a force of {1.5 * r.probe_press_force_n:g} N that is not "
                                      "along the probe axis (a knock from the side?); the descent was stopped")
            st = robot.robot_state()
            travel = float(np.dot(np.asarray(st.tcp_pose[:3], dtype=float) - p0, down))
            if phase == "baseline" and judge.phase != "baseline":
                phase = "descend"
            if phase == "descend" and judge.pressed:
                robot.speed_stop(cfg.safety.stop_decel_mps2)
                phase = "hold"
                say(f"probe check: pressed after {travel * 1e3:.1f} mm; holding {r.probe_press_hold_s:g} s")
            elif phase == "descend" and travel >= r.probe_press_travel_m:
                robot.speed_stop(cfg.safety.stop_decel_mps2)
                judge.timeout(f"the probe went {travel * 1e2:.1f} cm down (run.probe_press_travel_m = "
                              f"{r.probe_press_travel_m * 1e2:g} cm) without the wrist feeling "
                              f"{r.probe_press_force_n:g} N: is there a surface (a phantom, foam) under it?")
            if judge.verdict is None:
                if phase == "descend":
                    robot.speedl(twist, accel)
                    moved = True
                else:
                    robot.speedl(zero, accel)
            time.sleep(max(0.0, t_next - time.monotonic()))
    except BaseException as exc:
        # stop where it is (in contact the press stays at most the press force); back up unless the robot failed
        try:
            robot.speed_stop(cfg.safety.stop_decel_mps2)
            if moved and not isinstance(exc, DeviceError):
                say("probe check: interrupted; back to the start pose")
                robot.movel(start, r.home_speed_mps, r.home_accel_mps2)
        except DeviceError:
            pass
        raise
    finally:
        collector.release()
    robot.speed_stop(cfg.safety.stop_decel_mps2)
    if moved:
        say("probe check: back to the start pose")
        robot.movel(start, r.home_speed_mps, r.home_accel_mps2)
    for rd in (wrist, probe):
        rd.poll()   # the readings of the press and of the way back are not for whoever reads next (a rebias)
    return judge.verdict


class ProbeCheckRefused(RuntimeError):
    """The start-up press check found the load cell unusable and ``run.probe_check`` is 'refuse'."""


def startup_probe_check(cfg: Config, robot: Any, wrist: Any, probe: Any, *, say: Callable[[str], None],
                        event: Callable[[str], None], check_stop: Callable[[], None], dry_run: bool,
                        confirm: Callable[[str], bool] | None = None) -> PressVerdict | None:
    """``powersteer run``'s start-up step for a load-cell probe, at home before the rebias: the robot press
    (:func:`robot_press`), then by ``run.probe_check``: 'refuse' raises :class:`ProbeCheckRefused` for a stuck or
    unusable cell, 'warn' says so and goes on. Without a press (nothing under the probe, a dry run, the press
    not confirmed) the cell is not judged: a warning, and the run goes on. ``confirm(question)`` (None: go ahead)
    is asked before the press moves the robot."""
    mode = cfg.run.probe_check
    if mode == "off":
        return None
    r = cfg.run
    if dry_run:
        msg = ("warning: the load cell's press check was skipped (dry run: no motion); a stuck cell (the seed's "
               "saturated one) reads plausibly at rest, so check it: powersteer check probe --robot HOST")
        say(msg)
        event(msg)
        return None
    if confirm is not None and not confirm(
            f"press the probe on the surface below to check the load cell ({r.probe_press_force_n:g} N at most, "
            f"{r.probe_press_travel_m * 1e2:g} cm down at most, {r.probe_press_speed_mps * 1e3:g} mm/s)?"):
        v = PressVerdict("no_press", "load cell not checked: the press was not confirmed")
    else:
        v = robot_press(cfg, robot, wrist, probe, say=say, check_stop=check_stop)
    event(f"probe check: {v.status}: {v.reason}")
    if v.status == "ok":
        say(f"probe check ok: {v.reason}")
    elif v.status == "no_press":
        say(f"warning: {v.reason}. The run arms without it; the in-run cross-check against the wrist "
            "(safety.probe_follow_*) still watches hands-off contacts")
    elif mode == "refuse":
        raise ProbeCheckRefused(
            f"probe check: {v.reason}. With it the contact compensation, the contact fixture and the probe-force "
            "limit are blind, so the run does not arm (run.probe_check = refuse). Check the cell's amplifier "
            "(gain, reference voltage, the zero's position in the ADC range) and run again; --probe none runs "
            "without the probe, --set run.probe_check=warn arms anyway")
    else:
        say(f"WARNING probe check: {v.reason}; the contact compensation, the contact fixture and the probe-force "
            "limit are blind with this cell. Arming anyway (run.probe_check = warn)")
    return v


# ---------------------------------------------------------------------- the in-run cross-check
class ProbeFollowMonitor:
    """See the module docstring. :meth:`step` on plain numbers; :meth:`observe` from a controller's state."""

    def __init__(self, contact_n: float, min_ratio: float, window_s: float,
                 tip_moment_nm: float = math.inf) -> None:
        if not (contact_n > 0 and 0 < min_ratio < 1 and window_s > 0 and tip_moment_nm > 0):
            raise ValueError("ProbeFollowMonitor: contact_n, window_s, tip_moment_nm > 0 and 0 < min_ratio < 1")
        self.contact_n = float(contact_n)
        self.min_ratio = float(min_ratio)
        self.window_s = float(window_s)
        self.tip_moment_nm = float(tip_moment_nm)
        self._t_bad: float | None = None
        self.reported = False
        self.reports = 0
        self._wrist_seq: int | None = None
        self._lever_tcp: np.ndarray | None = None

    @classmethod
    def from_config(cls, cfg: Config) -> ProbeFollowMonitor:
        s = cfg.safety
        m = cls(s.probe_follow_contact_n, s.probe_follow_ratio, s.probe_follow_s, s.probe_follow_tip_moment_nm)
        m._lever_tcp = -np.asarray(cfg.frames.wrist_origin_tcp_m, dtype=float)   # sensor origin -> TCP
        return m

    def step(self, t: float, wrist_axial_n: float, probe_axial_n: float, hands_off: bool) -> str | None:
        """One wrist reading: the wrist's and the probe's zeroed force along the probe axis (N) and whether the
        hand is off the tool. Returns the report (once per episode) when the probe has not followed for
        ``window_s``."""
        engaged = hands_off and math.isfinite(wrist_axial_n) and abs(wrist_axial_n) >= self.contact_n
        if not engaged:
            self._t_bad = None
            return None
        p = probe_axial_n if math.isfinite(probe_axial_n) else 0.0
        ratio = p / wrist_axial_n
        if ratio >= self.min_ratio:
            self._t_bad = None
            self.reported = False
            return None
        if self._t_bad is None:
            self._t_bad = t
        if not self.reported and t - self._t_bad >= self.window_s:
            self.reported = True
            self.reports += 1
            return (f"warning probe sensor: hands off in contact, the wrist feels {wrist_axial_n:+.1f} N along the "
                    f"probe axis but the probe sensor shows {p:+.1f} N ({100 * ratio:.0f} %, below "
                    f"safety.probe_follow_ratio = {100 * self.min_ratio:g} %) for {t - self._t_bad:.2f} s "
                    f"(safety.probe_follow_s = {self.window_s:g} s): the cell does not respond (stuck or "
                    "saturated?), so the contact compensation and the probe-force limit are blind. Lift the probe "
                    "off the patient and check the cell: powersteer check probe")
        return None

    def observe(self, t: float, ctl: Any, robot_state: Any, wrist_sample: Any) -> str | None:
        """:meth:`step` from a :class:`~powersteer.core.controller.Controller` after its cycle: on a new wrist
        sample, its zeroed, gravity-compensated force (base frame) and the probe's newest zeroed reading
        (``last_probe_unfiltered_base``) along the probe axis; hands off from ``ctl.hands_off`` when set, else the
        wrist wrench's moment about the TCP below ``tip_moment_nm``."""
        if wrist_sample is None or robot_state is None or wrist_sample.seq == self._wrist_seq:
            return None
        self._wrist_seq = wrist_sample.seq
        raw = np.asarray(wrist_sample.wrench_sensor, dtype=float)
        pose = np.asarray(robot_state.tcp_pose, dtype=float)
        if not (np.all(np.isfinite(raw)) and np.all(np.isfinite(pose))):
            return None
        base_R_tcp = rotvec_to_matrix(pose[3:6])
        R = ctl.wrist_mount.base_R_sensor(base_R_tcp)
        w = ctl.gravity.compensate(raw - ctl.wrist_offset, R)
        f, tq = R @ w[:3], R @ w[3:6]
        axis = ctl.probe_mount.base_R_sensor(base_R_tcp)[:, 2]
        probe = np.asarray(ctl.last_probe_unfiltered_base, dtype=float)
        hands_off = ctl.hands_off
        if hands_off is None:
            lever = self._lever_tcp if self._lever_tcp is not None else np.zeros(3)
            m_tcp = tq - np.cross(base_R_tcp @ lever, f)
            hands_off = bool(np.linalg.norm(m_tcp) < self.tip_moment_nm)
        return self.step(t, float(axis @ f), float(axis @ probe), bool(hands_off))
