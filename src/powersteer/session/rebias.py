"""The in-run rebias and its decision, as a pure state machine stepped by the session's loop.

A sensor jump (``WRIST_JUMP`` / ``PROBE_JUMP``: a slipped zero, a knock) stays latched until both sensors are
rebiased; the operator asks for a rebias (``r`` + Enter) and the loop does it in place, at the current pose:

1. **stopping**: motion stops first (the controller is disarmed: the slew-limited stop), then, once the command is
   zero, the robot still (``analysis.stop_speed_mps``, ``calibration.still_angular_rps``), the inputs healthy and
   the tool at the home orientation (``run.rebias_home_tilt_deg``) or a gravity calibration loaded
   (:func:`rebias_refusal`), waited for up to ``run.rebias_settle_timeout_s``;
2. **averaging**: the controller's ``bias.samples`` average with its stillness check (the start-up's rebias,
   through the gravity model); a fault while averaging cancels it, and so does its time-out
   (:func:`rebias_timeout_s`);
3. the result: new offsets (the jump clears; motion stays off until the operator re-arms) or the old ones kept.

:class:`InRunRebias` holds no clock and touches no device: each cycle the session passes a :class:`RebiasInput`
(time, request, command, faults, robot speed, tilt, the controller's rebias status) and applies the
:class:`RebiasAction` list it returns, so the rules are tested deterministically on the twin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from powersteer.config import Config
from powersteer.core.frames import rotvec_to_matrix
from powersteer.core.types import FAULT_REASONS, Reason

__all__ = ["RebiasRefusal", "rebias_refusal", "fault_refusal", "tilt_from_home", "gravity_identified",
           "rebias_timeout_s", "RebiasInput", "RebiasAction", "InRunRebias", "fmt_vec"]


def fmt_vec(v: Any) -> str:
    return "(" + ", ".join(f"{float(x):.3f}" for x in v) + ")"


def tilt_from_home(cfg: Config, tcp_pose: Any) -> float:
    """The angle (rad) between the gravity direction in the tool frame at ``tcp_pose`` and at
    ``robot.home_tcp_pose``: what a gravity model has to explain (a turn about the vertical does not count).

    The gravity direction in the TCP frame is ``tcp_R_base @ e_z``, the third row of ``base_R_tcp``; the sensor is
    fixed to the tool, so the angle is the same in the sensor frame."""
    p = np.asarray(tcp_pose, dtype=float).reshape(-1)
    if p.shape != (6,) or not np.all(np.isfinite(p)):
        return math.nan
    u = rotvec_to_matrix(p[3:6])[2]
    h = rotvec_to_matrix(np.asarray(cfg.robot.home_tcp_pose[3:6], dtype=float))[2]
    c = np.cross(u, h)
    return math.atan2(math.sqrt(float(c @ c)), float(u @ h))


def gravity_identified(cfg: Config) -> bool:
    """A gravity model with identified parameters is loaded: ``gravity.model`` is not 'none' and its parameters
    came from ``gravity.calibration_file`` (the schema's defaults are the seed's tool, not this one)."""
    return cfg.gravity.model != "none" and bool(cfg.gravity.calibration_file)


def rebias_timeout_s(cfg: Config, probe_present: bool = True) -> float:
    """How long the controller's average may take: ``run.rebias_timeout_factor`` x ``bias.samples`` at the slower
    sensor's rate, plus ``run.first_sample_timeout_s`` (the start-up's and the in-run rebias, every world)."""
    slow = min([cfg.sensors.wrist_rate_hz] + ([cfg.sensors.probe_rate_hz] if probe_present else []))
    return cfg.run.rebias_timeout_factor * cfg.bias.samples / slow + cfg.run.first_sample_timeout_s


class RebiasRefusal(NamedTuple):
    """Why an in-run rebias cannot run now: ``code`` is "fault", "moving" or "tilt"; ``message`` is the operator's."""

    code: str
    message: str


def fault_refusal(faults: Any, probe_present: bool) -> RebiasRefusal | None:
    """The fault half of :func:`rebias_refusal` (also what cancels a running average): a fault other than the
    sensor jump the rebias clears; a stale probe counts unless there is no probe."""
    bad = sorted(r.value for r in faults
                 if r in FAULT_REASONS | {Reason.PROBE_STALE}
                 and r not in (Reason.WRIST_JUMP, Reason.PROBE_JUMP)
                 and not (r is Reason.PROBE_STALE and not probe_present))
    if not bad:
        return None
    return RebiasRefusal("fault", f"rebias refused: {', '.join(bad)} (a fault besides the sensor jump): the "
                         "average needs both sensors streaming and the robot's state. Wait until the inputs are "
                         "healthy again (the readers reconnect by themselves), then rebias again (r + Enter)")


def rebias_refusal(cfg: Config, *, faults: Any = (), speed_mps: float, angular_speed_rps: float, tilt_rad: float,
                   gravity_identified: bool, probe_present: bool = True) -> RebiasRefusal | None:
    """The in-run rebias decision before averaging (None: go ahead), checked in this order:

    * ``faults`` (the active reasons) hold a fault other than the sensor jump the rebias clears (``WRIST_JUMP``,
      ``PROBE_JUMP``): a stale or missing sensor or robot state cannot be averaged; a stale probe counts unless
      there is no probe (``probe_present``);
    * the robot moves: TCP speed at or above ``analysis.stop_speed_mps`` or turning at or above
      ``calibration.still_angular_rps``;
    * the tool is more than ``run.rebias_home_tilt_deg`` from the home orientation (``tilt_rad``, see
      :func:`tilt_from_home`) and no gravity calibration is loaded: a plain average there builds
      ``m g · 2 sin(tilt/2)`` of the tool's weight into the offset.

    A hand on the tool is the controller's stillness check's business (while it averages).
    """
    bad = fault_refusal(faults, probe_present)
    if bad is not None:
        return bad
    v_max, w_max = cfg.analysis.stop_speed_mps, cfg.calibration.still_angular_rps
    if not (speed_mps < v_max and angular_speed_rps < w_max):
        return RebiasRefusal("moving", f"rebias refused: the robot still moves ({speed_mps * 1e3:.1f} mm/s, "
                             f"{angular_speed_rps:.3f} rad/s; still is below {v_max * 1e3:g} mm/s, "
                             f"analysis.stop_speed_mps, and {w_max:g} rad/s, calibration.still_angular_rps) "
                             f"{cfg.run.rebias_settle_timeout_s:g} s after motion was stopped "
                             "(run.rebias_settle_timeout_s). Is something else moving it (the teach pendant, a "
                             "program)? Stop it, then rebias again (r + Enter)")
    tol = math.radians(cfg.run.rebias_home_tilt_deg)
    if not gravity_identified and not tilt_rad <= tol:
        g = cfg.gravity
        why = ("gravity.model = 'none'" if g.model == "none" else
               "no gravity calibration is loaded (gravity.calibration_file is empty; the gravity.* defaults are "
               "the seed's tool, not identified for this one)")
        weight = g.mass_kg * g.g_mps2 * 2.0 * math.sin(0.5 * tilt_rad) if math.isfinite(tilt_rad) else math.nan
        return RebiasRefusal("tilt", f"rebias refused: the tool is {math.degrees(tilt_rad):.1f} deg from the home "
                             f"orientation (allowed {cfg.run.rebias_home_tilt_deg:g} deg, run.rebias_home_tilt_deg) "
                             f"and {why}: an average here would build ~{weight:.2f} N of the tool's weight into the "
                             "offset. Bring the probe back to pointing straight down (the home orientation), or "
                             "calibrate the tool (powersteer calibrate gravity) and set gravity.calibration_file, "
                             "then rebias again (r + Enter)")
    return None


@dataclass(frozen=True)
class RebiasInput:
    """One cycle's inputs to :meth:`InRunRebias.step` (all read after the loop's step of that cycle)."""

    t: float                      # the cycle's time (s, the world's clock)
    requested: bool               # the operator asked for a rebias since the last cycle
    armed: bool                   # the controller is armed
    commanding: bool              # the cycle's command twist is not zero
    faults: frozenset             # the active fault reasons (and a stale probe), as the operator sees them
    speed_mps: float              # TCP speed (nan: no robot state)
    angular_speed_rps: float
    tilt_rad: float               # tilt_from_home at the current pose (nan: no robot state)
    averaging: bool               # the controller's average is running (Controller.rebiasing)
    result: Any = None            # Controller.last_rebias (``applied``, ``message``)
    jump: Reason | None = None    # the latched sensor jump (Controller.safety.jump)
    latched: bool = False         # a fault is latched (Controller.safety.latched)
    wrist_offset: Any = None      # the controller's offsets now (wrist 6, probe 3)
    probe_offset: Any = None
    wrist_error: str | None = None  # the wrist reader's last problem (a timed-out average says it)


class RebiasAction(NamedTuple):
    """What the session does for the machine: ``kind`` is "disarm", "start" (the controller's average),
    "cancel" (abandon it), "event" (a log event ``text``), "say" (the operator's message ``text``), "healthy_said"
    (the all-healthy note is said with the result) or "done" (the answer to the request: ``ok``, ``text``)."""

    kind: str
    text: str = ""
    ok: bool = False


class InRunRebias:
    """The in-run rebias/re-arm rules as a state machine: :attr:`phase` is None, "stopping" or "averaging"."""

    def __init__(self, cfg: Config, *, probe_present: bool = True, operator_input: bool = False) -> None:
        self.cfg = cfg
        self.probe_present = probe_present
        self.operator_input = operator_input
        self.phase: str | None = None
        self.until = 0.0                    # the phase's deadline (the world's clock)
        self.before: tuple[np.ndarray, np.ndarray] | None = None   # the offsets when the average began
        self.jump: Reason | None = None     # the sensor jump latched when the average began
        self.timeout_s = rebias_timeout_s(cfg, probe_present)

    @property
    def busy(self) -> bool:
        return self.phase is not None

    def step(self, x: RebiasInput) -> list[RebiasAction]:
        """One cycle: a new request, waiting for stillness, averaging (see the module docstring)."""
        cfg, out = self.cfg, []
        if x.requested:
            if self.phase is None:
                if x.armed:
                    out.append(RebiasAction("disarm"))   # the command goes to zero under the safety's slew limit
                out.append(RebiasAction("event", "rebias requested" + (" while armed: stopping first" if x.armed
                                                                       else "")))
                out.append(RebiasAction("say", "rebias requested: hands off the tool"
                                        + ("; stopping motion first" if x.armed else "")))
                self.phase = "stopping"
                self.until = x.t + cfg.run.rebias_settle_timeout_s
            else:
                out.append(RebiasAction("say", "a rebias is already running; wait for its result"))
        if self.phase == "stopping":
            self._stopping(x, out)
        elif self.phase == "averaging":
            self._averaging(x, out)
        return out

    def _finish(self, out: list[RebiasAction], ok: bool, message: str, event: str | None = None) -> None:
        out.append(RebiasAction("event", event if event is not None else ("rebias done" if ok else message)))
        out.append(RebiasAction("say", message))
        out.append(RebiasAction("done", message, ok))
        self.phase = None

    def _stopping(self, x: RebiasInput, out: list[RebiasAction]) -> None:
        cfg = self.cfg
        v, w, tilt = x.speed_mps, x.angular_speed_rps, x.tilt_rad
        refusal = rebias_refusal(cfg, faults=x.faults, speed_mps=v, angular_speed_rps=w, tilt_rad=tilt,
                                 gravity_identified=gravity_identified(cfg), probe_present=self.probe_present)
        if refusal is None and not x.commanding:
            self.before = (np.array(x.wrist_offset, dtype=float), np.array(x.probe_offset, dtype=float))
            self.jump = x.jump
            out.append(RebiasAction("start"))
            self.phase = "averaging"
            self.until = x.t + self.timeout_s
            out.append(RebiasAction("event", f"rebias: averaging {cfg.bias.samples} samples per sensor; robot at "
                                    f"{v * 1e3:.3f} mm/s, {w:.4f} rad/s, tilt {math.degrees(tilt):.2f} deg from "
                                    "home; hands off"))
            out.append(RebiasAction("say", f"rebias: averaging {cfg.bias.samples} samples per sensor; keep hands "
                                    "off the tool"))
        elif refusal is not None and (refusal.code == "tilt" or x.t >= self.until):
            self._finish(out, False, refusal.message)
        elif x.t >= self.until:
            self._finish(out, False, "rebias refused: the command did not come to zero within "
                         f"{cfg.run.rebias_settle_timeout_s:g} s (run.rebias_settle_timeout_s); rebias again "
                         "(r + Enter)")

    def _averaging(self, x: RebiasInput, out: list[RebiasAction]) -> None:
        bad = fault_refusal(x.faults, self.probe_present)
        jump_kept = f" and {x.jump.value} stays latched" if x.jump else ""
        if x.averaging and bad is not None:
            # a fault while averaging (a dropout, a stale robot state): the readings around it are not one
            # still, hands-off set; the average is abandoned and the old offsets kept
            out.append(RebiasAction("cancel"))
            self._finish(out, False, "rebias cancelled: " + bad.message.removeprefix("rebias refused: ")
                         + ". The old offsets are kept" + jump_kept)
        elif not x.averaging:
            rb = x.result
            if rb.applied:
                w0, p0 = self.before
                wo, po = np.asarray(x.wrist_offset), np.asarray(x.probe_offset)
                dw, dp = wo - w0, po - p0
                out.append(RebiasAction("event", f"rebias offsets: wrist {fmt_vec(wo)} (change {fmt_vec(dw)}), "
                                        f"probe {fmt_vec(po)} (change {fmt_vec(dp)})"))
                if x.latched:
                    out.append(RebiasAction("healthy_said"))   # said here: motion stays off until the re-arm
                self._finish(out, True, (
                    f"rebias done ({rb.message}): wrist offset changed by {fmt_vec(dw)} N, N·m; probe by "
                    f"{fmt_vec(dp)} N" + (f"; the {self.jump.value} latch is cleared" if self.jump else "")
                    + ". Motion stays off until you re-arm" + (" (press Enter)" if self.operator_input else "")),
                    event=f"rebias: {rb.message}")
            else:
                self._finish(out, False, (
                    f"rebias refused ({rb.message}): a hand on the tool, or the tool moving? The old offsets "
                    "are kept" + jump_kept + ". Take your hands off the tool, keep the robot still, then rebias "
                    "again (r + Enter)"), event=f"rebias: {rb.message}")
        elif x.t >= self.until:
            out.append(RebiasAction("cancel"))
            self._finish(out, False, (
                f"rebias cancelled: not finished within {self.timeout_s:.1f} s (the sensors stopped sending? wrist: "
                f"{x.wrist_error or 'no error'}); the old offsets are kept. Rebias again (r + Enter)"),
                event="rebias timed out waiting for samples: cancelled")
