"""The contact-force hold and the respiratory gate (issue 13): a breathing patient under a held probe.

With the seed's pose hold the probe keeps its pose when the hand lets go and the contact fixture only forbids
motion away from the patient, so the contact force swings with the skin (stiffness x excursion: ~30 N for 10 mm
of breathing). :class:`ForceHold` (``fixture.hold.mode = "force"``) replaces the contact fixture while the probe
touches the patient (hybrid force/motion control, wave-2 references §2):

* the contact normal ``n`` is estimated online from the probe force's direction (low-passed, the direction of
  the probe's sliding removed so friction does not tilt it, and only while the surface is nearly still: a
  breathing surface drags the probe and friction tilts the force), fast at first in a contact and slow once
  settled unless the fast low-pass turns away (a curved patient); ``fixture.surface_normal_base`` is the
  fallback before the first contact;
* along ``n`` the velocity is a PI force loop on the contact force ``F_n = f·n`` about the target ``F_t``,
  plus the feedforward of the surface's velocity estimated online (the TCP's normal velocity plus the force's
  rate over the tissue stiffness: ``v_s = v·n + dF_n/dt / k``, low-passed); tangential motion stays the
  admittance law's;
* the target is the sonographer's: while the hand presses (or pulls) along the normal beyond
  ``press_threshold_n``, the target follows the measured contact force (a first-order lag of ``follow_tau_s``)
  and the law's normal motion is added; when the hand stops or lets go, the target is held;
* safety: above ``backoff_fraction`` x ``safety.probe_force_limit_n`` the probe backs off along ``n`` (at up to
  ``backoff_speed_mps``), also after a fault (:meth:`relief`, applied after the safety stage) and while the probe
  sensor is saturated or lost: then the wrist sensor's force (gravity-compensated, before contact compensation:
  the hand's push plus the patient's) stands in for the probe's; after a lift-off the probe re-approaches at
  ``reapproach_speed_mps``; the normal excursion from where the hold started is
  bounded by ``max_excursion_m`` and the loop's normal speed by ``max_normal_speed_mps``, so a cough or a shift
  is never chased beyond the caps.

:class:`RespiratoryGate` estimates the breathing phase online from the probe's normal motion and the contact
force (the surface's estimated position ``s = (x - x0)·n + F_n / k``, ``x0`` where the hold started): each
breath is timed on its steep parts (its ascent and descent through the middle of its span), which give its
own period and start under Lujan's waveform; the phase runs from that start; the gate is open within
``gate_half_width`` of the end-exhale.

Pure and deterministic (no clocks, no I/O); plain floats on the per-cycle path.
"""

from __future__ import annotations

import math
from typing import Literal

from powersteer.core.schema import F, Section

__all__ = ["HoldParams", "ForceHold", "RespiratoryGate"]


class HoldParams(Section):
    """``fixture.hold``: what holds the probe on the patient when the hand lets go."""

    mode: Literal["pose", "force"] = F(
        "pose", "pose: the seed's hold (the robot keeps its pose, the contact fixture forbids motion away); force: "
        "the contact-force hold of issue 13 (force regulation along the estimated normal)")
    press_threshold_n: float = F(
        0.5, "the hand presses (or pulls) along the normal beyond this: the target follows the contact force "
        "(2x the z deadband, a quarter of the fixture's pull release; assumed)", gt=0.0)
    press_dwell_s: float = F(0.15, "the press (or pull) must last this long (a deliberate press is sustained; the "
                             "hand-force estimate's transients in fast motion are not; as fixture.pull_release_s)",
                             ge=0.0, le=2.0)
    follow_tau_s: float = F(0.2, "the target's lag behind the measured force while the hand presses (assumed)",
                            gt=0.0)
    force_gain_mps_per_n: float = F(
        0.004, "proportional gain of the force loop: a crossover k·g ~ 10 rad/s on 2500 N/m tissue, below the "
        "50 Hz probe sensor's delay limit (Mathiassen et al. 2016 reach 16.6 Hz with a faster sensor; tuned on "
        "the twin)", gt=0.0, le=0.1)
    force_integral_per_s: float = F(
        4.0, "integral rate of the force loop (its zero, rad/s; removes the error a P loop leaves at the "
        "breathing frequency; tuned on the twin)", ge=0.0, le=50.0)
    feedforward_gain: float = F(
        0.8, "share of the estimated surface velocity fed forward (0: the PI loop alone; the feedforward of a "
        "disturbance, wave-2 references §2; on the twin 0.8 cut the breathing-hold force error from +-0.7 N to "
        "+-0.15 N)", ge=0.0, le=1.0)
    feedforward_cutoff_hz: float = F(5.0, "low-pass of the surface-velocity estimate (breathing < 0.5 Hz, a cough "
                                     "~2 Hz; assumed)", gt=0.0)
    integral_speed_mps: float = F(0.02, "the integral term's share of the normal speed is capped at this "
                                  "(anti-windup; twice breathing's peak surface speed; assumed)", gt=0.0)
    stiffness_n_per_m: float = F(
        2500.0, "tissue stiffness the surface estimate uses (abdominal tissue 1.5-6 N/mm, issue 13; assumed)",
        gt=0.0)
    force_cutoff_hz: float = F(15.0, "low-pass of the contact force the loop uses (the 50 Hz probe's noise; "
                               "assumed)", gt=0.0)
    normal_cutoff_hz: float = F(0.5, "low-pass of the normal estimate's direction (assumed)", gt=0.0)
    normal_still_speed_mps: float = F(
        0.005, "the normal estimate follows the force's direction only while the surface's estimated speed is "
        "below this (the end-exhale and end-inhale of a breath; a moving surface drags the probe and friction "
        "tilts the force: on the twin's cylinder 3-4 deg on the exhale descent, 11 deg in a cough; half the "
        "quiet breath's steepest ~10 mm/s; tuned on the twin)", gt=0.0)
    normal_settle_s: float = F(
        3.0, "after this long in a contact the normal estimate low-passes at normal_slow_cutoff_hz (before: at "
        "normal_cutoff_hz, to leave the fallback and the touch-down quickly; assumed)", ge=0.0)
    normal_slow_cutoff_hz: float = F(
        0.05, "low-pass of the normal estimate's direction once settled (averages the probe's noise: on the "
        "twin's breathing scan the lateral jitter 0.0060 -> 0.0039 mm at 0.05 Hz; tuned on the twin)", gt=0.0)
    normal_agree_deg: float = F(
        2.0, "settled, the normal estimate still moves at normal_cutoff_hz while the fast low-pass is further "
        "than this from it (a turning surface: a scan over a curved patient; assumed)", gt=0.0, le=30.0)
    slide_speed_mps: float = F(0.002, "tangential speed above which the sliding direction is removed from the "
                               "force's direction (friction; assumed)", gt=0.0)
    max_normal_speed_mps: float = F(
        0.1, "the loop's normal speed cap: a cough (~15 mm in 0.3 s, 80 mm/s at its fastest) is followed at most "
        "this fast (assumed)", gt=0.0, le=0.25)
    max_excursion_m: float = F(
        0.03, "the normal excursion from where the hold started, each way (2x a 15 mm breath; assumed)", gt=0.0)
    backoff_fraction: float = F(
        0.9, "back off along the normal above this fraction of safety.probe_force_limit_n (assumed)", gt=0.0,
        le=1.0)
    backoff_gain_mps_per_n: float = F(0.01, "back-off speed per newton above the back-off force (assumed)", gt=0.0)
    backoff_speed_mps: float = F(0.15, "back-off speed cap (assumed)", gt=0.0, le=0.25)
    lift_off_grace_s: float = F(
        0.5, "after a lift-off the force loop (and the last surface-velocity estimate) keeps going this long before "
        "the slow re-approach: a receding wall (a cough's return) is followed (assumed)", ge=0.0, le=2.0)
    reapproach_speed_mps: float = F(0.01, "after a lift-off the probe re-approaches at this speed (assumed)",
                                    gt=0.0, le=0.05)
    min_contact_n: float = F(
        2.0, "a held target is never below this (a let-go at a light touch still holds contact; assumed)", ge=0.0)
    wrist_cutoff_hz: float = F(10.0, "low-pass of the wrist force standing in for a blind probe (assumed)",
                               gt=0.0)
    gate_half_width: float = F(0.15, "the gate is open within this fraction of a cycle of the end-exhale "
                               "(as twin.phantom.breathing.gate_half_width)", gt=0.0, le=0.5)
    gate_min_period_s: float = F(2.0, "breaths shorter than this are not breaths (a cough; 30/min)", gt=0.0)
    gate_max_period_s: float = F(10.0, "breaths longer than this are not breaths (6/min)", gt=0.0)
    gate_lujan_n: int = F(
        2, "the breathing waveform's shape the gate assumes: Lujan's h = A sin^(2n)(pi phase), n = 2 the typical "
        "free-breathing exponent with a flat end-exhale plateau (Lujan et al., Med. Phys. 26:715, 1999; as "
        "twin.phantom.breathing.lujan_n)", ge=1, le=4)
    gate_level: float = F(
        0.5, "the level, as a fraction of each breath's trough-to-peak span, whose ascent and descent time the "
        "breath (mid-span: where the waveform is steepest and the trough's and peak's errors weigh least; "
        "assumed)", gt=0.05, lt=0.95)
    gate_min_amplitude_m: float = F(
        0.002, "a breath spans at least this (trough to peak) to be timed: below it, the surface estimate's "
        "wander (~1 mm on the twin's plateau) and the force loop's residue (assumed; quiet breathing 5-15 mm, "
        "issue 13)", gt=0.0)
    gate_smoothing_hz: float = F(
        5.3, "low-pass of the surface estimate before timing (30 ms; breathing < 0.5 Hz; assumed)", gt=0.0)
    gate_period_gain: float = F(
        0.3, "step gain of the mean breath period the phase runs at until the next breath is timed (about the "
        "last 3 breaths; breath-to-breath period variability 10-20 %, twin.phantom.breathing.period_cv; "
        "assumed)", gt=0.0, le=1.0)
    gate_spike_rate_mps: float = F(
        0.04, "a rise faster than this is a spike (a cough: 15 mm in 0.3 s, ~50 mm/s on average, issue 13), not "
        "the breath's (quiet breathing's steepest ~10 mm/s at 10 mm and 4 s; a deep breath's up to ~35 mm/s): "
        "a too-short 'breath' is cut at the spike's foot (assumed)", gt=0.0)
    gate_lost_cycles: float = F(
        1.5, "no breath timed for this many mean periods after the last one ended: the phase is unknown and the "
        "gate closed (assumed)", gt=1.0, le=5.0)


_ALPHAS: dict[tuple[float, float], float] = {}
#: the normal estimate and the respiratory gate are updated every this many cycles (100 Hz at 500 Hz)
_SLOW = 5


def _alpha(cutoff_hz: float, dt: float) -> float:
    """A first-order low-pass's step gain (cached: the control period repeats)."""
    key = (cutoff_hz, dt)
    a = _ALPHAS.get(key)
    if a is None:
        a = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)
        if len(_ALPHAS) < 256:
            _ALPHAS[key] = a
    return a


class RespiratoryGate:
    """Online breathing phase and end-exhale gate from the surface's estimated normal position (see module).

    Each breath is detected on its exhale descent, where the signal is steep and well observed (the end-exhale
    plateau is not: there the estimate wanders by about as much as the plateau's height): the signal's trough
    ``b`` (its minimum since the last breath) and the peak ``P`` after it give the level ``L = b + q (P - b)``
    (``q = gate_level``); when the signal falls through ``L`` after the peak the breath's ascent through ``L`` is
    looked up in the recent history. For Lujan's waveform ``h = A sin^(2n)(pi phi)`` (phase 0 at end-exhale)
    both crossings lie ``phi_q = asin(q^(1/2n)) / pi`` from the breath's ends, so the breath's own period is
    ``T = (t_down - t_up) / (1 - 2 phi_q)`` and its start ``(t_up + t_down) / 2 - T / 2``; the phase runs from
    that start over ``T``, and on through the following breath at the mean of the recent periods, held at the
    descent's phase ``1 - phi_q`` until the next breath is detected (a breath cannot be past its descent before
    the descent is seen). A "breath" too short to be one is a spike (a cough): it is forgotten, the trough kept,
    the peak taken from before the spike's foot (or the last breath's span). The gate is open within
    ``gate_half_width`` of the end-exhale (phase 0)."""

    def __init__(self, p: HoldParams, update_period_s: float) -> None:
        """``update_period_s``: how often :meth:`update` is called (the history covers gate_max_period_s)."""
        self.p = p
        n2 = 2 * p.gate_lujan_n
        self.phi_q = math.asin(p.gate_level ** (1.0 / n2)) / math.pi
        self._n = max(int(math.ceil(p.gate_max_period_s / update_period_s)) + 2, 16)
        self._lag_s = 1.0 / (2.0 * math.pi * p.gate_smoothing_hz)
        self.reset()

    def reset(self) -> None:
        self._x: float | None = None
        self._ts = [0.0] * self._n      # the smoothed signal's recent history (a ring)
        self._xs = [0.0] * self._n
        self._i = 0
        self._count = 0
        self.lo = self.hi = 0.0
        self._t_lo = self._t_hi = 0.0
        self.start: float | None = None     # the last detected breath's start (its end-exhale centre)
        self.period: float | None = None    # that breath's period
        self.mean_period: float | None = None
        self._span_prev: float | None = None   # the last timed breath's trough-to-peak span
        self.phase: float | None = None
        self.gate = False

    def _ascent(self, level: float, t_peak: float) -> float | None:
        """The time the history rose through ``level`` last before ``t_peak`` (interpolated)."""
        n, ts, xs = self._n, self._ts, self._xs
        j = (self._i - 1) % n
        k = 0
        while k < self._count - 1 and ts[j] > t_peak:
            j = (j - 1) % n
            k += 1
        while k < self._count - 1:
            i = (j - 1) % n
            if xs[i] < level <= xs[j]:
                return ts[i] + (ts[j] - ts[i]) * (level - xs[i]) / (xs[j] - xs[i])
            j = i
            k += 1
        return None

    def _foot(self, t_up: float) -> float:
        """Where the rise through ``t_up`` began to be faster than gate_spike_rate_mps (a spike's foot)."""
        n, ts, xs = self._n, self._ts, self._xs
        rate = self.p.gate_spike_rate_mps
        j = (self._i - 1) % n
        k = 0
        while k < self._count - 1 and ts[j] > t_up:
            j = (j - 1) % n
            k += 1
        while k < self._count - 1:
            i = (j - 1) % n
            if xs[j] - xs[i] < rate * (ts[j] - ts[i]):
                return ts[i]
            j = i
            k += 1
        return ts[j]

    def _max_between(self, t0: float, t1: float) -> tuple[float, float]:
        """The history's largest value in [t0, t1] and its time."""
        n, ts, xs = self._n, self._ts, self._xs
        best, tb = -math.inf, t0
        j = (self._i - 1) % n
        for _ in range(self._count):
            tj = ts[j]
            if tj < t0:
                break
            if tj <= t1 and xs[j] > best:
                best, tb = xs[j], tj
            j = (j - 1) % n
        return (best, tb) if best > -math.inf else (self.lo, self._t_lo)

    def update(self, t: float, s: float, dt: float) -> None:
        """One cycle: ``s`` the surface's estimated position along the normal (m)."""
        p = self.p
        if self._x is None:
            self._x = self.lo = self.hi = s
            self._t_lo = self._t_hi = t
        x_prev = self._x
        t_prev = self._ts[(self._i - 1) % self._n] if self._count else t
        x = self._x = x_prev + _alpha(p.gate_smoothing_hz, dt) * (s - x_prev)
        self._ts[self._i] = t
        self._xs[self._i] = x
        self._i = (self._i + 1) % self._n
        self._count = min(self._count + 1, self._n)
        if x < self.lo or t - self._t_lo > p.gate_max_period_s:
            # a new trough (or the last is older than a breath can be): the peak is looked for after it
            self.lo = self.hi = x
            self._t_lo = self._t_hi = t
        elif x > self.hi and x > x_prev:    # a peak grows on a rise only (not on a spike's fall)
            self.hi = x
            self._t_hi = t
        span = self.hi - self.lo
        if span >= p.gate_min_amplitude_m:
            level = self.lo + p.gate_level * span
            if x < level <= x_prev:         # the descent through the level: a breath
                t_down = t_prev + (t - t_prev) * (x_prev - level) / (x_prev - x) if x_prev > x else t
                t_up = self._ascent(level, self._t_hi)
                T = (t_down - t_up) / (1.0 - 2.0 * self.phi_q) if t_up is not None else math.nan
                if p.gate_min_period_s <= T <= p.gate_max_period_s:
                    # the smoothing's lag (a first-order low-pass delays slow signals by 1 / (2 pi f_c))
                    self.start = 0.5 * (t_up + t_down) - 0.5 * T - self._lag_s
                    self.period = T
                    m = self.mean_period
                    self.mean_period = T if m is None else m + p.gate_period_gain * (T - m)
                    self._span_prev = span
                    self.lo = self.hi = x       # the next breath's trough is looked for from here
                    self._t_lo = self._t_hi = t
                elif T < p.gate_min_period_s:
                    # too short for a breath (a cough on top of one): forget the spike, keep the trough; the
                    # peak is the breath's before the spike
                    self.hi, self._t_hi = self._max_between(self._t_lo, self._foot(t_up))
                    if self._span_prev is not None:   # a spike on the rise: the breath spans as the last one
                        self.hi = max(self.hi, self.lo + self._span_prev)
                else:
                    self.lo = self.hi = x
                    self._t_lo = self._t_hi = t
        ph = None
        if self.start is not None:
            u = (t - self.start) / self.period
            if u < 1.0:
                ph = u
            else:
                u = (t - self.start - self.period) / self.mean_period   # the next breath, not yet detected
                if u < p.gate_lost_cycles:
                    ph = min(u, 1.0 - self.phi_q)
        self.phase = ph
        if ph is None:
            self.gate = False
        else:
            w = p.gate_half_width
            self.gate = ph < w or ph > 1.0 - w


class ForceHold:
    """The contact-force hold (see module). One :meth:`apply` per healthy cycle, :meth:`relief` after the safety
    stage on every cycle."""

    def __init__(self, p: HoldParams, fallback_normal: tuple[float, float, float], engage_n: float,
                 release_n: float, force_limit_n: float, period_s: float) -> None:
        self.p = p
        nx, ny, nz = fallback_normal
        m = math.sqrt(nx * nx + ny * ny + nz * nz)
        self.fallback = (nx / m, ny / m, nz / m)
        self.engage, self.release = engage_n, release_n
        self.limit_n = force_limit_n
        self.backoff_n = p.backoff_fraction * force_limit_n
        self.period_s = period_s
        self.gate_estimator = RespiratoryGate(p, _SLOW * period_s)
        self._agree_cos = math.cos(math.radians(p.normal_agree_deg))
        self._gains_dt = -1.0
        self._gains = (0.0,) * 5
        self.reset()

    def gains(self, dt: float) -> tuple[float, float, float, float, float]:
        """The low-passes' step gains at ``dt`` (normal, force, wrist, surface velocity, target follow); cached."""
        if dt != self._gains_dt:
            p = self.p
            self._gains = (_alpha(p.normal_cutoff_hz, dt), _alpha(p.force_cutoff_hz, dt),
                           _alpha(p.wrist_cutoff_hz, dt), _alpha(p.feedforward_cutoff_hz, dt),
                           1.0 - math.exp(-dt / p.follow_tau_s))
            self._gains_dt = dt
        return self._gains

    def reset(self) -> None:
        self.normal = self.fallback
        self._normal_fast = self.fallback   # the normal's fast low-pass (see _update_normal)
        self._contact_s = 0.0               # how long this contact has lasted
        self.in_contact = False
        self.holding = False          # the hold has started (a contact was made); ends when the hand lifts
        self.target_n: float | None = None
        self.force_n = 0.0            # the contact force along the normal the loop uses (filtered)
        self.force_raw_n = 0.0
        self._f_prev: float | None = None
        self._integral = 0.0
        self._v_surface = 0.0
        self.anchor: tuple[float, float, float] | None = None  # where the hold started (TCP, base frame)
        self._gate_origin = (0.0, 0.0, 0.0)   # the TCP where the hold started: the gate's signal's origin
        self.pressing = False
        self._was_pressing = False
        self._press_t = 0.0
        self.lift_off = False
        self._reapproach_from: float | None = None
        self._lift_t = 0.0
        self._k = 0
        self.blind = False
        self._wrist_n = 0.0
        self.modified = False
        self.gate_estimator.reset()

    # ------------------------------------------------------------------ estimates
    def _update_normal(self, f: list[float], v: list[float], dt: float) -> None:
        fx, fy, fz = f
        nx, ny, nz = self.normal
        # remove the probe's sliding direction (friction acts along it)
        vn = v[0] * nx + v[1] * ny + v[2] * nz
        tx, ty, tz = v[0] - vn * nx, v[1] - vn * ny, v[2] - vn * nz
        ts = math.sqrt(tx * tx + ty * ty + tz * tz)
        if ts > self.p.slide_speed_mps:
            tx, ty, tz = tx / ts, ty / ts, tz / ts
            ft = fx * tx + fy * ty + fz * tz
            fx, fy, fz = fx - ft * tx, fy - ft * ty, fz - ft * tz
        m = math.sqrt(fx * fx + fy * fy + fz * fz)
        if m < self.engage:
            return
        fx, fy, fz = fx / m, fy / m, fz / m
        # two low-passes of the direction: the fast one (normal_cutoff_hz) leaves the fallback and follows a
        # turning surface; once settled in a contact (normal_settle_s) the estimate is the slow one
        # (normal_slow_cutoff_hz), unless the fast one is further than normal_agree_deg from it. The slow one
        # averages the probe's noise (~0.06 deg in the fast one, which times the breathing's 10 mm normal motion
        # was a scan's lateral jitter of a few micrometres)
        p = self.p
        a = _alpha(p.normal_cutoff_hz, dt)
        gx, gy, gz = self._normal_fast
        gx += a * (fx - gx)
        gy += a * (fy - gy)
        gz += a * (fz - gz)
        m = math.sqrt(gx * gx + gy * gy + gz * gz)
        gx, gy, gz = gx / m, gy / m, gz / m
        self._normal_fast = (gx, gy, gz)
        if self._contact_s >= p.normal_settle_s and gx * nx + gy * ny + gz * nz > self._agree_cos:
            a = _alpha(p.normal_slow_cutoff_hz, dt)
        nx += a * (fx - nx)
        ny += a * (fy - ny)
        nz += a * (fz - nz)
        m = math.sqrt(nx * nx + ny * ny + nz * nz)
        self.normal = (nx / m, ny / m, nz / m)

    def contact_force(self, f_probe: list[float] | None, f_wrist: list[float] | None, dt: float) -> float | None:
        """The contact force along the normal (filtered), from the probe or, when the probe is blind, the wrist."""
        nx, ny, nz = self.normal
        g = self.gains(dt)
        if f_wrist is not None:
            w = f_wrist[0] * nx + f_wrist[1] * ny + f_wrist[2] * nz
            self._wrist_n += g[2] * (w - self._wrist_n)
        if f_probe is not None:
            self.blind = False
            raw = f_probe[0] * nx + f_probe[1] * ny + f_probe[2] * nz
        elif f_wrist is not None:
            self.blind = True
            raw = self._wrist_n
        else:
            self.blind = True
            return None
        self.force_raw_n = raw
        self.force_n += g[1] * (raw - self.force_n)
        return self.force_n

    # ------------------------------------------------------------------ the stage
    def apply(self, v: list[float], pos: list[float] | None, vel: list[float] | None, dt: float,
              f_probe: list[float] | None, f_wrist: list[float] | None, hand: list[float] | None,
              t: float) -> list[float]:
        """The twist with its normal part replaced by the hold while in contact (``v`` modified in place).

        ``f_probe``: the patient's force on the probe (base frame, unfiltered newest), None when the probe is
        not usable (stale, saturated); ``f_wrist``: the wrist's gravity-compensated force (base frame, hand plus
        patient), None if unknown; ``hand``: the hand's own force (contact-compensated, filtered), None if not
        known apart from the patient's; ``pos``/``vel``: the TCP's position and linear velocity (base frame)."""
        p = self.p
        self.modified = False
        vel = vel if vel is not None else (0.0, 0.0, 0.0)
        # the normal estimate and the gate run every _SLOW cycles (their signals are slow: 0.5 Hz, breathing)
        self._k += 1
        slow = self._k >= _SLOW
        if slow:
            self._k = 0
            # the force's direction is the normal's only while the surface is (nearly) still: a moving surface
            # (a breath's steep parts, a cough) drags the probe tangentially and friction tilts the force
            if f_probe is not None and abs(self._v_surface) < p.normal_still_speed_mps:
                self._update_normal(f_probe, vel, _SLOW * dt)
        nx, ny, nz = self.normal
        F = self.contact_force(f_probe, f_wrist, dt)
        x_n = pos[0] * nx + pos[1] * ny + pos[2] * nz if pos is not None else 0.0
        v_meas = vel[0] * nx + vel[1] * ny + vel[2] * nz
        # contact with hysteresis
        if F is not None:
            if F >= self.engage:
                self.in_contact = True
            elif F < self.release:
                self.in_contact = False
        self._contact_s = self._contact_s + dt if self.in_contact else 0.0
        hand_n = 0.0 if hand is None else hand[0] * nx + hand[1] * ny + hand[2] * nz
        # pressing (or pulling) with hysteresis: on above the threshold, off below half of it, each for the dwell
        a_h = abs(hand_n) if hand is not None else 0.0
        change = (a_h < 0.5 * p.press_threshold_n) if self.pressing else (a_h > p.press_threshold_n)
        self._press_t = self._press_t + dt if change else 0.0
        if change and self._press_t >= p.press_dwell_s:
            self.pressing = not self.pressing
            self._press_t = 0.0
        pulling_away = self.pressing and hand_n > 0.0
        if self.in_contact and not self.holding:
            self.holding = True
            self.target_n = max(self.force_raw_n, p.min_contact_n)   # the unfiltered force: the filter lags
            self._integral = 0.0
            self._f_prev = F
            self.anchor = (pos[0], pos[1], pos[2]) if pos is not None else None
            self._gate_origin = self.anchor or (0.0, 0.0, 0.0)
            self.gate_estimator.reset()
        if not self.holding:
            return v
        vn_law = v[0] * nx + v[1] * ny + v[2] * nz
        # the surface's velocity estimate (feedforward) and position (the gate)
        if F is not None:
            dF = (F - self._f_prev) / dt if self._f_prev is not None else 0.0
            self._f_prev = F
            if self.in_contact:
                vs = v_meas + dF / p.stiffness_n_per_m
                self._v_surface += self._gains[3] * (vs - self._v_surface)
                if slow:
                    # the normal position from where the hold started: the normal estimate's turning (its first
                    # second on a tilted patient) moves it little, unlike x·n about the base's origin
                    o = self._gate_origin
                    x_rel = x_n - (o[0] * nx + o[1] * ny + o[2] * nz)
                    self.gate_estimator.update(t, x_rel + F / p.stiffness_n_per_m, _SLOW * dt)
        grace = False
        if not self.in_contact:
            # lift-off: a hand pulling away ends the hold; else the loop goes on for a grace time, then a slow,
            # bounded re-approach
            if pulling_away:
                self.holding = False
                self.lift_off = False
                self._reapproach_from = None
                return v
            if not self.lift_off:
                self.lift_off = True
                self._lift_t = t
                self._reapproach_from = x_n
            grace = t - self._lift_t < p.lift_off_grace_s and F is not None
        if not self.in_contact and not grace:
            vn = -p.reapproach_speed_mps
            self._integral = 0.0
        else:
            if self.in_contact:
                self.lift_off = False
                self._reapproach_from = None
            was_pressing = self._was_pressing
            if self.pressing and self.in_contact:
                # the sonographer sets the force: the target follows the measured force, the law moves the probe
                self.target_n += self._gains[4] * (F - self.target_n)
                self.anchor = (pos[0], pos[1], pos[2]) if pos is not None else None
            elif was_pressing:
                self.target_n = max(self.target_n, p.min_contact_n)   # let go: the target is held
            e = F - self.target_n
            g = p.force_gain_mps_per_n
            self._integral += e * dt
            ilim = p.integral_speed_mps / (g * p.force_integral_per_s) if p.force_integral_per_s > 0 else 0.0
            self._integral = min(max(self._integral, -ilim), ilim)
            if self.pressing:
                # the hand moves the probe relative to the moving surface
                vn = vn_law + p.feedforward_gain * self._v_surface
                self._integral = 0.0
            else:
                vn = g * (e + p.force_integral_per_s * self._integral) + p.feedforward_gain * self._v_surface
            vn = min(max(vn, -p.max_normal_speed_mps), p.max_normal_speed_mps)
        self._was_pressing = self.pressing
        # bounded excursion from where the hold started (toward the patient and away)
        if self.anchor is not None and pos is not None:
            a = self.anchor   # a point: the excursion is measured along the present normal estimate
            ex = (pos[0] - a[0]) * nx + (pos[1] - a[1]) * ny + (pos[2] - a[2]) * nz
            if ex <= -p.max_excursion_m and vn < 0.0:
                vn = 0.0
            if ex >= p.max_excursion_m and vn > 0.0:
                vn = 0.0
        # the probe-force limit: back off along the normal (never blocked by the excursion cap)
        if F is not None and F > self.backoff_n:
            vn = max(vn, min(p.backoff_gain_mps_per_n * (F - self.backoff_n), p.backoff_speed_mps))
        d = vn - vn_law
        v[0] += d * nx
        v[1] += d * ny
        v[2] += d * nz
        self.modified = True
        return v

    def relief(self, cmd: list[float], f_probe: list[float] | None, f_wrist: list[float] | None,
               dt: float, stopped: bool) -> list[float] | None:
        """After the safety stage: while the command is stopped (a fault, disarmed) and the probe was in contact,
        a contact force above the back-off force gets a back-off along the normal; None = leave the command."""
        if not stopped:
            return None
        F = self.contact_force(f_probe, f_wrist, dt)
        if F is None or not self.holding or F <= self.backoff_n:
            return None
        p = self.p
        s = min(p.backoff_gain_mps_per_n * (F - self.backoff_n), p.backoff_speed_mps)
        nx, ny, nz = self.normal
        return [s * nx, s * ny, s * nz, 0.0, 0.0, 0.0]

    def record(self) -> dict:
        """The hold's state for the log (``/control/hold``)."""
        g = self.gate_estimator
        return {
            "mode": "force", "holding": self.holding, "in_contact": self.in_contact, "pressing": self.pressing,
            "lift_off": self.lift_off, "blind": self.blind,
            "target_n": self.target_n if self.target_n is not None else float("nan"),
            "force_n": self.force_n, "normal_base": list(self.normal), "v_surface_mps": self._v_surface,
            "phase": g.phase if g.phase is not None else float("nan"), "gate": bool(g.gate),
        }
