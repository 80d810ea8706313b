"""The safety supervisor: the last block before the command (SPEC §3 step 8; literature.md §4).

Use, once per control cycle (``t`` = the controller's monotonic time now; each sample's ``.t`` is
its arrival time on the same clock)::

    sup = SafetySupervisor(cfg.safety, cfg.control.period_s)
    found = sup.check(t, robot_state, wrist_sample, probe_sample)   # faults and degradations now
    if not sup.probe_ok:
        probe_force_base = None          # contact compensation, fixture and probe limit disabled
    ...law, contact compensation, fixture -> twist_base...
    twist_cmd, reasons = sup.limit(twist_base, tcp_pos_base, probe_force_base, found)
    # send twist_cmd; log reasons (every intervention, never silent)
    sup.rearm()                          # operator request; True if the latch was cleared

``check`` finds (in this order, no duplicates):

* ``NAN_INPUT`` — a NaN/inf in the wrist wrench, the probe force, the robot pose or twist, or a
  sample time (also raised by ``limit`` for a non-finite twist, TCP position or probe force);
* ``WRIST_STALE`` — no wrist sample, or ``t - wrist.t > wrist_stale_s``;
* ``WRIST_FORCE_LIMIT`` — ``|f|`` of the raw wrist sample above ``wrist_force_limit_n`` (the norm
  does not depend on the frame);
* ``SENSOR_SATURATED`` — a raw wrist force (torque) axis at or beyond ``wrist_range_n`` (``wrist_range_nm``),
  or a raw probe axis at or beyond ``probe_range_n``: the true value is unknown (a fault for both sensors);
* a *frozen* stream counts as stale: ``frozen_samples`` consecutive readings, each bit-identical to the one
  before, while the measured TCP speed is above ``frozen_min_speed_mps`` (a real sensor's noise and the
  motion change every reading; a still, noise-free bench may repeat them, so a still robot is not judged);
* ``PROBE_LOST_IN_CONTACT`` — with ``PROBE_STALE``, when the last usable probe force showed contact
  (``contact_force_n``, the fixture's engage force; ``probe_lost_in_contact_stops``): without the probe the
  contact compensation, the fixture and the probe-force limit are blind, so this one always latches;
* ``PROBE_STALE`` — no probe sample or ``t - probe.t > probe_stale_s``. A fault only if
  ``require_probe``; otherwise a degradation: ``probe_ok`` is False and the reason is reported;
* ``ROBOT_STALE`` — no robot state, or ``t - robot.t > robot_stale_s``;
* ``ROBOT_FAULT`` — ``robot_state.running`` is False.

The *sensor jump* test (``WRIST_JUMP`` / ``PROBE_JUMP``: a bias jump, or the two sensors disagreeing) needs the
forces in one frame with the offsets and the tool's weight removed, which only the controller has: it calls
``observe_forces(t, wrist_wrench_base, probe_force_base, grip_lever_base, tcp_lever_base)`` once per new wrist
sample (the zeroed, gravity-compensated wrist wrench *before* contact compensation, the newest usable probe force
or ``None``, and the levers from the sensor origin to the grip point and to the TCP). The residual
``r = wrist force - probe force`` is the hand's force (a contact force is felt by both sensors), and
``u = wrist torque - grip × r - tcp × probe`` is the torque no force at the grip or the TCP explains (the hand's
twist). A change of ``r`` between two wrist samples above ``jump_step_n``, or of the probe force above
``jump_probe_step_n``, is a candidate; ``jump_window_s`` later the means of ``r``, ``u`` and of the wrist force over
the window after it are compared with those over the window before:

* the residual must have moved by more than ``jump_persist_n`` (a touch-down moves both sensors and leaves ``r``);
* if the probe's mean moved more than the wrist's, it is ``PROBE_JUMP``: no hand, release or touch-down changes the
  probe without the wrist;
* otherwise it is ``WRIST_JUMP`` only if ``r`` stays above ``jump_release_n`` (a hand letting go takes ``r`` to
  zero) and ``u`` moved by more than ``jump_torque_nm + jump_grip_tol_m · |Δr|``: a hand stepping its pull on the
  handle changes the torque as a force at (about) the grip does, a slipped zero of the force channels does not.

A step is judged only with ``jump_window_s`` of gap-free history before it: a gap between wrist samples longer
than ``wrist_stale_s``, the probe coming or going, or a NaN / stale input restarts the history (across a gap or a
stall the hand's force moved for real); while another fault holds the latch the test rests (the command is zero;
the fault stop's braking and a reconnecting sensor's backlog move the readings) and restarts after the re-arm, so a
jump during a stop becomes part of the new baseline. The fault is declared at the first wrist sample
``jump_window_s`` after the step and latched until ``rebiased()`` (new offsets): a re-arm alone is refused.
Not seen: steps below both step thresholds, a wrist jump along the sensor-to-grip line (it has the torque of a hand
pushing along the handle), a wrist jump that takes ``r`` to about zero, and a probe fault that starts together with
a larger step of the hand (then attributed to the wrist).

Faults (``FAULT_REASONS``, plus ``PROBE_STALE`` when ``require_probe``) latch. From the cycle the
fault is first seen, the command ramps linearly from the last command sent to exactly zero in
``fault_stop_cycles`` cycles (``(N-1)/N, …, 1/N, 0`` of it: never growing, ignoring the slew limit)
and then stays zero, with ``FAULT_STOP`` in the reasons each cycle, until ``rearm()`` succeeds:
the ramp is finished and the last ``check``/``limit`` found no fault. The supervisor starts
un-latched (arming the controller is the controller's business, ``Reason.NOT_ARMED``). After a
re-arm the command starts from zero under the slew limit; the controller should ``reset()`` a
stateful law.

``limit`` on the healthy path, in order (linear part in m/s, angular part in rad/s):

1. probe force ``|F_probe| >= probe_force_limit_n``: the linear motion into the patient is removed,
   retreat and sideways motion kept. "Into the patient" is ``-n`` with ``n`` the direction of the
   measured patient force on the probe (it points out of the patient; see ``fixtures``' sign
   convention), or a fixed outward ``surface_normal_base`` given to the constructor.
   ``PROBE_FORCE_LIMIT`` is reported every cycle the force is at or over the limit. Because this
   protects the patient, it is applied again after the slew limit: it may stop motion into the
   patient faster than ``max_linear_accel_mps2``.
2. workspace box: per axis, within braking distance of a face the speed toward it is capped at
   ``sqrt(2·a_b·d)`` (``d`` the distance to the face, ``a_b = max_linear_accel_mps2/√3`` so that
   braking on three axes at once stays within the slew limit); on or beyond a face the outward
   component is removed
   (``WORKSPACE``). Motion back into the box is never changed. The TCP stops at the face to within
   about ``a·period²`` (micrometres); the robot's own safety planes remain the hard limit.
3. linear speed capped on the vector norm (``SPEED_CAP``); 4. angular speed likewise
   (``ANGULAR_SPEED_CAP``);
5. slew: the change of the linear and of the angular vector per cycle is at most
   ``accel·period_s`` (``ACCEL_CAP``). The output lies between the last command and the capped
   target, so it never exceeds the speed caps.

A limit's reason is reported when it changed the command (the probe limit: whenever in force).
Every call costs a few microseconds of plain float arithmetic.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from math import isfinite

import numpy as np

from powersteer.core.params import SafetyParams
from powersteer.core.types import FAULT_REASONS, ProbeSample, Reason, RobotState, WrenchSample
from powersteer.core.vectors import Vec, all_finite
from powersteer.core.vectors import floats as _floats

__all__ = ["SafetySupervisor"]



class SafetySupervisor:
    """Input checks, fault latch with a bounded stop ramp, and the command limits (see module doc)."""

    def __init__(
        self, cfg: SafetyParams, period_s: float, surface_normal_base: Vec | None = None,
        contact_force_n: float | None = None, probe_frozen_check: bool = True,
    ) -> None:
        if not (period_s > 0.0 and math.isfinite(period_s)):
            raise ValueError(f"safety: period_s must be the positive control period in s, got {period_s!r}")
        self.cfg = cfg
        self.period_s = float(period_s)
        # the frozen-stream check on the probe: off for a quantised sensor that repeats readings by nature
        self._probe_frozen = bool(probe_frozen_check)
        self._fault_set = frozenset(FAULT_REASONS | ({Reason.PROBE_STALE} if cfg.require_probe else set()))
        # in contact = the last usable probe force at or above this (the contact fixture's engage force);
        # losing the probe then is a fault (safety.probe_lost_in_contact_stops)
        self._contact_n = None if contact_force_n is None or not cfg.probe_lost_in_contact_stops \
            else float(contact_force_n)
        if surface_normal_base is None:
            self._normal: tuple[float, float, float] | None = None
        else:
            nx, ny, nz = _floats(surface_normal_base, 3, "surface_normal_base")
            nn = math.hypot(nx, ny, nz)
            if not (nn > 1e-12 and math.isfinite(nn)):
                raise ValueError(
                    f"surface_normal_base: must be a non-zero finite 3-vector, got {surface_normal_base!r}"
                )
            self._normal = (nx / nn, ny / nn, nz / nn)
        self._vmax = cfg.max_linear_speed_mps
        self._wmax = cfg.max_angular_speed_rps
        self._dv = cfg.max_linear_accel_mps2 * self.period_s
        self._dw = cfg.max_angular_accel_rps2 * self.period_s
        self._two_ab = 2.0 * cfg.max_linear_accel_mps2 / math.sqrt(3.0)
        self._lo = tuple(cfg.workspace_min_m)
        self._hi = tuple(cfg.workspace_max_m)
        self._n_stop = int(cfg.fault_stop_cycles)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Un-latched, last command zero (a fresh supervisor)."""
        self._last = [0.0] * 6
        self._latched = False
        self._ramp_from = [0.0] * 6
        self._ramp_k = 0
        self._inputs_healthy = True
        self._probe_ok = False
        self._in_contact = False
        self._w_obj: WrenchSample | None = None   # the last wrist sample checked, and its result
        self._w_res = (False, False)
        self._p_obj: ProbeSample | None = None
        self._p_nan = False
        self._p_sat = False
        self._w_vals: tuple | None = None   # the previous readings and how many in a row repeated them
        self._w_same = 0
        self._p_vals: tuple | None = None
        self._p_same = 0
        self._jump: Reason | None = None   # a confirmed sensor jump, latched until rebiased()
        #: jump-test record: candidates seen, and the largest change of the residual's mean over a candidate
        #: that was not a release (|mean after| above jump_release_n) and not a fault (N): the margin to
        #: jump_persist_n
        self.jump_candidates = 0
        self.jump_max_benign_n = 0.0
        #: (t, kind, force change N, level after N, twist change N·m, fault) of the first 64 candidates
        self.jump_log: list[tuple] = []
        #: the probe force comes through a correction (issue 7): its transients widen the PROBE_JUMP bound by
        #: safety.jump_probe_corrected_n (set by whoever attaches the correction)
        self.probe_corrected = False
        self._jump_reset()

    def _jump_reset(self) -> None:
        """Forget the jump test's history (not a latched jump)."""
        self._j_prev: tuple | None = None   # (w, p, x, probe present, t) of the previous wrist sample
        self._j_hist: deque = deque(maxlen=256)   # (t, r) of the recent wrist samples
        self._j_cand: list | None = None    # [t_step, r_pre, reason, sum of r after, n]

    @property
    def jump(self) -> Reason | None:
        """The latched sensor jump (``WRIST_JUMP`` / ``PROBE_JUMP``), or None."""
        return self._jump

    def rebiased(self) -> None:
        """New bias offsets were applied: a latched sensor jump is cleared (a re-arm may follow)."""
        self._jump = None
        self._jump_reset()

    def observe_forces(self, t: float, wrist_wrench_base: Vec, probe_force_base: Vec | None,
                       grip_lever_base: Vec, tcp_lever_base: Vec) -> Reason | None:
        """The sensor jump test on one new wrist sample (see the module doc); returns a newly confirmed jump.

        ``wrist_wrench_base``: the zeroed, gravity-compensated wrist wrench before contact compensation (base
        frame, torque about the sensor origin); ``probe_force_base``: the newest usable probe force (None: none);
        ``grip_lever_base`` / ``tcp_lever_base``: the sensor origin to the grip point / to the TCP (m, base frame).
        """
        cfg = self.cfg
        if cfg.jump_step_n <= 0.0 or self._jump is not None:
            return None
        if self._latched:
            # stopping or stopped for another fault: no motion to protect, and the stop itself (braking harder than
            # the slew limit, a sensor reconnecting with a backlog) moves the readings; judged again after a re-arm
            if self._j_prev is not None:
                self._jump_reset()
            return None
        wx, wy, wz, tx, ty, tz = _floats(wrist_wrench_base, 6, "wrist_wrench_base")
        have_p = probe_force_base is not None
        px, py, pz = _floats(probe_force_base, 3, "probe_force_base") if have_p else (0.0, 0.0, 0.0)
        gx, gy, gz = _floats(grip_lever_base, 3, "grip_lever_base")
        cx, cy, cz = _floats(tcp_lever_base, 3, "tcp_lever_base")
        if not (isfinite(wx + wy + wz + tx + ty + tz + px + py + pz) and isfinite(t)):
            self._jump_reset()
            return None
        rx, ry, rz = wx - px, wy - py, wz - pz
        # the torque no force at the grip (the hand's r) or at the TCP (the contact's p) explains: the hand's twist
        x = (rx, ry, rz,
             tx - (gy * rz - gz * ry) - (cy * pz - cz * py),
             ty - (gz * rx - gx * rz) - (cz * px - cx * pz),
             tz - (gx * ry - gy * rx) - (cx * py - cy * px),
             wx, wy, wz)
        prev = self._j_prev
        if prev is not None and (prev[3] != have_p or not 0.0 <= t - prev[4] <= cfg.wrist_stale_s):
            # the probe came or went (the residual changes by the contact force), or the samples had a gap (the
            # hand's force moved meanwhile): not a step of one sample
            self._jump_reset()
            prev = None
        win = cfg.jump_window_s
        hist = self._j_hist
        cand = self._j_cand
        found = None
        # judged only on a full window of gap-free history before the step (after a start, a gap or an input
        # fault the history restarts)
        if cand is None and prev is not None and hist and hist[0][0] <= t - win:
            x0, p0 = prev[2], prev[1]
            dp = math.hypot(px - p0[0], py - p0[1], pz - p0[2])
            if math.hypot(rx - x0[0], ry - x0[1], rz - x0[2]) > cfg.jump_step_n or (
                    have_p and dp > cfg.jump_probe_step_n):
                pre = [a for tt, a in hist if tt >= t - win] or [x0]
                n = len(pre)
                mean = [sum(a[k] for a in pre) / n for k in range(9)]
                cand = self._j_cand = [t, mean, None, [0.0] * 9, 0]
        if cand is not None:
            acc = cand[3]
            for k in range(9):
                acc[k] += x[k]
            cand[4] += 1
            if t - cand[0] >= win:
                n = cand[4]
                post = [a / n for a in acc]
                pre = cand[1]
                d = [post[k] - pre[k] for k in range(9)]
                change = math.hypot(d[0], d[1], d[2])      # the residual (hand force) moved by this
                twist = math.hypot(d[3], d[4], d[5])       # the unexplained torque moved by this
                level = math.hypot(post[0], post[1], post[2])
                dw = math.hypot(d[6], d[7], d[8])                              # the wrist's own change
                dp = math.hypot(d[6] - d[0], d[7] - d[1], d[8] - d[2])        # the probe's (p = w - r)
                kind = cand[2] = Reason.WRIST_JUMP if dw >= dp else Reason.PROBE_JUMP
                # the probe moved and the wrist did not: no hand does that (a hand, a release and a touch-down
                # all move the wrist); the wrist moved: a fault only if it is not a release (the residual stays
                # off zero) and the step carries no torque of a force at the grip or the TCP (a knock on the
                # sensor or a slipped zero, not a hand on the handle)
                persist = cfg.jump_persist_n
                if kind is Reason.PROBE_JUMP and self.probe_corrected:
                    persist += cfg.jump_probe_corrected_n
                fault = change > persist and (
                    kind is Reason.PROBE_JUMP or (level > cfg.jump_release_n
                                                   and twist > cfg.jump_torque_nm + cfg.jump_grip_tol_m * change))
                self.jump_candidates += 1
                if len(self.jump_log) < 64:
                    self.jump_log.append((cand[0], cand[2].value, round(change, 3), round(level, 3),
                                          round(twist, 4), fault))
                if fault:
                    found = self._jump = cand[2]
                elif kind is Reason.PROBE_JUMP or level > cfg.jump_release_n:
                    self.jump_max_benign_n = max(self.jump_max_benign_n, change)
                self._j_cand = None
        hist.append((t, x))
        self._j_prev = ((wx, wy, wz), (px, py, pz), x, have_p, t)
        return found

    @property
    def latched(self) -> bool:
        """True from a fault until a successful ``rearm()``."""
        return self._latched

    @property
    def probe_ok(self) -> bool:
        """The last ``check`` saw a fresh, finite probe sample (contact logic may use it)."""
        return self._probe_ok

    @property
    def last_command(self) -> np.ndarray:
        """The twist returned by the last ``limit`` call."""
        return np.array(self._last)

    def rearm(self) -> bool:
        """Clear the fault latch if the stop ramp is done and the inputs were healthy; returns success."""
        if not self._latched:
            return True
        if self._ramp_k < self._n_stop or not self._inputs_healthy:
            return False
        self._latched = False
        self._last = [0.0] * 6
        return True

    # ------------------------------------------------------------------ checks
    def check(
        self,
        t: float,
        robot_state: RobotState | None,
        wrist_sample: WrenchSample | None,
        probe_sample: ProbeSample | None,
    ) -> tuple[Reason, ...]:
        """Faults and degradations of this cycle's inputs (empty tuple when all is well)."""
        cfg = self.cfg
        nan = not math.isfinite(t)
        wrist_stale = wrist_force = probe_stale = robot_stale = robot_fault = saturated = False
        n_frozen = cfg.frozen_samples
        moving = False
        if n_frozen and robot_state is not None:
            tw0 = robot_state.tcp_twist
            moving = math.hypot(float(tw0[0]), float(tw0[1]), float(tw0[2])) > cfg.frozen_min_speed_mps

        if wrist_sample is None:
            wrist_stale = True
        else:
            # a sample's contents are checked once, when it is first seen (samples own their arrays)
            if wrist_sample is not self._w_obj:
                w = _floats(wrist_sample.wrench_sensor, 6, "wrist_sample.wrench_sensor")
                w_nan = not (all_finite(w) and math.isfinite(wrist_sample.t))
                w_sat = not w_nan and (max(abs(w[0]), abs(w[1]), abs(w[2])) >= cfg.wrist_range_n
                                       or max(abs(w[3]), abs(w[4]), abs(w[5])) >= cfg.wrist_range_nm)
                vals = tuple(w)
                self._w_same = self._w_same + 1 if (moving and vals == self._w_vals) else 0
                self._w_vals = vals
                self._w_res = (w_nan, not w_nan and math.hypot(w[0], w[1], w[2]) > cfg.wrist_force_limit_n, w_sat)
                self._w_obj = wrist_sample
            w_nan, wrist_force, w_sat = self._w_res
            if w_nan:
                nan = True
            else:
                saturated = w_sat
                wrist_stale = t - wrist_sample.t > cfg.wrist_stale_s or (0 < n_frozen <= self._w_same)

        probe_ok = False
        if probe_sample is None:
            probe_stale = True
        else:
            if probe_sample is not self._p_obj:
                f = _floats(probe_sample.force_sensor, 3, "probe_sample.force_sensor")
                self._p_nan = not (all_finite(f) and math.isfinite(probe_sample.t))
                self._p_sat = not self._p_nan and max(abs(f[0]), abs(f[1]), abs(f[2])) >= cfg.probe_range_n
                vals = tuple(f)
                self._p_same = self._p_same + 1 if (moving and self._probe_frozen and vals == self._p_vals) else 0
                self._p_vals = vals
                self._p_obj = probe_sample
            if self._p_nan:
                nan = True
            elif self._p_sat:
                saturated = True
            elif t - probe_sample.t > cfg.probe_stale_s or (0 < n_frozen <= self._p_same):
                probe_stale = True
            else:
                probe_ok = True

        if robot_state is None:
            robot_stale = True
        else:
            pose = _floats(robot_state.tcp_pose, 6, "robot_state.tcp_pose")
            tw = _floats(robot_state.tcp_twist, 6, "robot_state.tcp_twist")
            # a finite sum means every term is finite (the scan is only for an overflowing sum)
            if not (
                (isfinite(sum(pose) + sum(tw)) or (all_finite(pose) and all_finite(tw)))
                and isfinite(robot_state.t)
            ):
                nan = True
            else:
                robot_stale = t - robot_state.t > cfg.robot_stale_s
            robot_fault = not robot_state.running

        out: list[Reason] = []
        if nan:
            out.append(Reason.NAN_INPUT)
        if wrist_stale:
            out.append(Reason.WRIST_STALE)
        if wrist_force:
            out.append(Reason.WRIST_FORCE_LIMIT)
        if saturated:
            out.append(Reason.SENSOR_SATURATED)
        if probe_stale:
            out.append(Reason.PROBE_STALE)
            if self._in_contact:
                out.append(Reason.PROBE_LOST_IN_CONTACT)
        if robot_stale:
            out.append(Reason.ROBOT_STALE)
        if robot_fault:
            out.append(Reason.ROBOT_FAULT)
        self._probe_ok = probe_ok and not nan
        if (nan or wrist_stale or robot_stale) and self._j_prev is not None:
            self._jump_reset()   # the jump test restarts on fresh, gap-free inputs
        fs = self._fault_set
        self._inputs_healthy = not out or fs.isdisjoint(out)
        return tuple(out)

    # ------------------------------------------------------------------ limits
    def limit(
        self,
        twist_base: Vec,
        tcp_pos_base: Vec | None,
        probe_force_base: Vec | None,
        faults: Iterable[Reason] = (),
    ) -> tuple[np.ndarray, tuple[Reason, ...]]:
        """The command to send and every reason it differs from ``twist_base``.

        ``faults``: what ``check`` found this cycle (passed through to the reasons; latching ones
        start the stop ramp). ``tcp_pos_base``: TCP position (m, base frame); ``None`` means the
        position is unknown, which is treated as ``ROBOT_STALE``. ``probe_force_base``: the patient's
        force on the probe (N, base frame) or ``None`` when no usable probe reading exists.
        """
        v = _floats(twist_base, 6, "twist_base")
        p = None if tcp_pos_base is None else _floats(tcp_pos_base, 3, "tcp_pos_base")
        pf = None if probe_force_base is None else _floats(probe_force_base, 3, "probe_force_base")
        out, reasons = self.limit_list(v, p, pf, faults)
        return np.array(out), reasons

    def limit_list(
        self,
        v: list[float],
        p: list[float] | None,
        pf: list[float] | None,
        faults: Iterable[Reason] = (),
    ) -> tuple[list[float], tuple[Reason, ...]]:
        """:meth:`limit` on plain float lists (the controller's hot path); returns a new list."""
        reasons = list(faults)
        if self._jump is not None and self._jump not in reasons:
            reasons.append(self._jump)   # a sensor jump holds until rebiased()
        fs = self._fault_set
        fault = bool(reasons) and not fs.isdisjoint(reasons)

        total = sum(v)
        if p is None:
            # no position: the robot state is missing or stale, or was not used because of a NaN input
            if Reason.ROBOT_STALE not in reasons and Reason.NAN_INPUT not in reasons:
                reasons.append(Reason.ROBOT_STALE)
            fault = True
        else:
            total += sum(p)
        if pf is not None:
            total += sum(pf)
            if self._contact_n is not None:
                self._in_contact = math.hypot(pf[0], pf[1], pf[2]) >= self._contact_n
        # a finite sum means every term is finite; only an overflowing or NaN sum needs the scan
        bad = not isfinite(total) and not (
            all_finite(v) and (p is None or all_finite(p)) and (pf is None or all_finite(pf))
        )
        if bad:
            if Reason.NAN_INPUT not in reasons:
                reasons.insert(0, Reason.NAN_INPUT)
            fault = True
        self._inputs_healthy = not fault

        if fault and not self._latched:
            self._latched = True
            self._ramp_from = self._last
            self._ramp_k = 0
        if self._latched:
            k = self._ramp_k = min(self._ramp_k + 1, self._n_stop)
            if k >= self._n_stop:
                out = [0.0] * 6
            else:
                frac = 1.0 - k / self._n_stop
                out = [x * frac for x in self._ramp_from]
            reasons.append(Reason.FAULT_STOP)
            self._last = out
            return list(out), tuple(reasons)

        # ---- healthy path; p is a finite position here
        assert p is not None
        vx, vy, vz, wx, wy, wz = v

        # 1. probe force limit
        into = None
        if pf is not None:
            fmag = math.hypot(pf[0], pf[1], pf[2])
            if fmag >= self.cfg.probe_force_limit_n:
                into = self._normal or (pf[0] / fmag, pf[1] / fmag, pf[2] / fmag)
                nx, ny, nz = into
                vn = vx * nx + vy * ny + vz * nz
                if vn < 0.0:
                    vx -= vn * nx
                    vy -= vn * ny
                    vz -= vn * nz
                reasons.append(Reason.PROBE_FORCE_LIMIT)

        # 2. workspace box: braking curve toward each face; a cap at or above the speed cap can never
        #    bind after step 3, so it is not applied (it would only bend an over-speed target)
        lo, hi, two_ab, vmax = self._lo, self._hi, self._two_ab, self._vmax
        vl = [vx, vy, vz]
        ws = False
        for i in range(3):
            vi = vl[i]
            if vi > 0.0:
                d = hi[i] - p[i]
                cap = math.sqrt(two_ab * d) if d > 0.0 else 0.0
                if vi > cap and cap < vmax:
                    vl[i] = cap
                    ws = True
            elif vi < 0.0:
                d = p[i] - lo[i]
                cap = math.sqrt(two_ab * d) if d > 0.0 else 0.0
                if -vi > cap and cap < vmax:
                    vl[i] = -cap
                    ws = True
        if ws:
            reasons.append(Reason.WORKSPACE)
        vx, vy, vz = vl

        # 3./4. speed caps on the vector norms
        s = math.hypot(vx, vy, vz)
        if s > self._vmax:
            g = self._vmax / s
            vx, vy, vz = vx * g, vy * g, vz * g
            reasons.append(Reason.SPEED_CAP)
        s = math.hypot(wx, wy, wz)
        if s > self._wmax:
            g = self._wmax / s
            wx, wy, wz = wx * g, wy * g, wz * g
            reasons.append(Reason.ANGULAR_SPEED_CAP)

        # 5. slew limit on the vector change per cycle
        last = self._last
        slew = False
        dx, dy, dz = vx - last[0], vy - last[1], vz - last[2]
        dn = math.hypot(dx, dy, dz)
        if dn > self._dv:
            g = self._dv / dn
            vx, vy, vz = last[0] + dx * g, last[1] + dy * g, last[2] + dz * g
            slew = True
        dx, dy, dz = wx - last[3], wy - last[4], wz - last[5]
        dn = math.hypot(dx, dy, dz)
        if dn > self._dw:
            g = self._dw / dn
            wx, wy, wz = last[3] + dx * g, last[4] + dy * g, last[5] + dz * g
            slew = True
        if slew:
            reasons.append(Reason.ACCEL_CAP)

        # 1 again: the slew limit must not carry motion into the patient
        if into is not None:
            nx, ny, nz = into
            vn = vx * nx + vy * ny + vz * nz
            if vn < 0.0:
                vx -= vn * nx
                vy -= vn * ny
                vz -= vn * nz

        out = [vx, vy, vz, wx, wy, wz]
        self._last = out
        return list(out), tuple(reasons)
