"""The operator's messages: one per fault onset (what happened, the parameter that decided it, what to do),
and the small formatters the session's messages and status line share."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from powersteer.config import Config
from powersteer.core.types import Reason

__all__ = ["Names", "FaultAnnouncer", "fault_message", "sentence", "fmt_faults", "ms"]


@dataclass(frozen=True)
class Names:
    """How the messages name the devices: the robot's host and the sensors' specs (as the operator gave them)."""

    host: str = "the robot"
    wrist: str = "wrist"
    probe: str = "probe"


def sentence(text: str) -> str:
    """``text`` ending in a full stop (unless it ends with one, a question or an exclamation mark already)."""
    t = text.rstrip()
    return t if t.endswith((".", "?", "!")) else t + "."


def fmt_faults(reasons: Any) -> str:
    return ", ".join(sorted(r.value for r in reasons)) or "-"


def ms(x: float) -> str:
    return f"{x * 1e3:.2f}" if math.isfinite(x) else "-"


def fault_message(cfg: Config, r: Reason, t: float, *, names: Names, wrist: Any = None, probe: Any = None,
                  wrist_error: str | None = None, probe_error: str | None = None, probe_present: bool = True,
                  operator_input: bool = False) -> str | None:
    """The operator's message for the onset of ``r`` at ``t`` (None: nothing to say). ``wrist``/``probe`` are the
    loop's newest samples (their age is said), ``*_error`` the readers' last problems."""
    s = cfg.safety
    if r is Reason.WRIST_STALE:
        age = (t - wrist.t) if wrist is not None else math.inf
        return (f"FAULT wrist sensor {names.wrist}: no sample for {age * 1e3:.0f} ms (safety.wrist_stale_s "
                f"= {s.wrist_stale_s * 1e3:g} ms): the command ramps to zero, the robot stops. "
                + (f"Last problem: {wrist_error}. " if wrist_error else "")
                + "The reader reconnects by itself; re-arm once the sensor is back")
    if r is Reason.PROBE_STALE:
        if not probe_present:
            return None
        kind = "FAULT" if s.require_probe else "warning"
        return (f"{kind} probe sensor {names.probe}: stale (safety.probe_stale_s = {s.probe_stale_s * 1e3:g} ms): "
                + ("the robot stops" if s.require_probe
                   else "contact compensation and the contact fixture are off until it is back"))
    if r is Reason.PROBE_LOST_IN_CONTACT:
        age = (t - probe.t) if probe is not None else math.inf
        how = (f"no sample for {age * 1e3:.0f} ms" if age > s.probe_stale_s else
               f"its readings froze ({s.frozen_samples} identical readings while the robot moved, "
               "safety.frozen_samples)")
        return (f"FAULT probe sensor {names.probe}: {how} (safety.probe_stale_s = {s.probe_stale_s * 1e3:g} ms) "
                "while the probe touched the patient (its last reading was at or above the contact force, "
                f"fixture.engage_force_n = {cfg.fixture.engage_force_n:g} N). Without it the contact compensation, "
                "the contact fixture and the probe-force limit are blind, so the robot stopped "
                "(safety.probe_lost_in_contact_stops). "
                + (f"Last problem: {sentence(probe_error)} " if probe_error else "")
                + "Check the probe sensor's cable; the reader reconnects by itself. Once the probe streams "
                "again, re-arm" + (" (press Enter)" if operator_input else "")
                + " and guide the probe off or along the patient as before")
    if r is Reason.ROBOT_STALE:
        return (f"FAULT robot state from {names.host} is older than {s.robot_stale_s * 1e3:g} ms "
                "(safety.robot_stale_s): stopping; re-arm once the robot streams again")
    if r is Reason.WRIST_FORCE_LIMIT:
        return (f"FAULT wrist force above {s.wrist_force_limit_n:g} N (safety.wrist_force_limit_n): "
                "a collision or a sensor fault? stopped; re-arm to resume")
    if r is Reason.NAN_INPUT:
        return "FAULT a NaN/inf reached the controller (a sensor or robot value): stopped; re-arm to resume"
    if r is Reason.SENSOR_SATURATED:
        return (f"FAULT a sensor reads at its range (safety.wrist_range_n = {s.wrist_range_n:g} N, "
                f"wrist_range_nm = {s.wrist_range_nm:g} N·m, probe_range_n = {s.probe_range_n:g} N): the true force "
                "is unknown; stopped. Check the load and the sensor, then re-arm")
    if r in (Reason.WRIST_JUMP, Reason.PROBE_JUMP):
        which = "wrist" if r is Reason.WRIST_JUMP else "probe"
        how = ("type r + Enter to rebias here, then Enter to re-arm" if operator_input
               else "rebias here (RunSession.rebias), then re-arm")
        return (f"FAULT the {which} sensor's reading stepped without a hand that could explain it (a slipped "
                "zero, a knock on the sensor, or the two sensors disagreeing; safety.jump_*): stopped. Take "
                f"the hand off the tool, {how}; a re-arm alone is refused until the rebias")
    return None  # ROBOT_FAULT: the run ends right after with the robot's status


class FaultAnnouncer:
    """Says :func:`fault_message` once per onset: :meth:`announce` each cycle with the active faults (they become
    :attr:`active`, the status line's). A probe lost in contact is said once, as the fault it is: its stale probe's
    warning ('contact compensation ... off') is not said with it. ``errors()`` -> the wrist and probe readers'
    last problems."""

    def __init__(self, cfg: Config, names: Names, say: Any, *, probe_present: bool = True,
                 operator_input: bool = False, errors: Any = None) -> None:
        self.cfg = cfg
        self.names = names
        self.say = say
        self.probe_present = probe_present
        self.operator_input = operator_input
        self.errors = errors if errors is not None else (lambda: (None, None))
        self.active: frozenset[Reason] = frozenset()

    def announce(self, faults: frozenset[Reason], t: float, wrist: Any = None, probe: Any = None) -> None:
        new = faults - self.active
        if new:
            wrist_error, probe_error = self.errors()
            for r in sorted(new, key=lambda r: r.value):
                if r is Reason.PROBE_STALE and Reason.PROBE_LOST_IN_CONTACT in faults:
                    continue
                text = fault_message(self.cfg, r, t, names=self.names, wrist=wrist, probe=probe,
                                     wrist_error=wrist_error, probe_error=probe_error,
                                     probe_present=self.probe_present, operator_input=self.operator_input)
                if text is not None:
                    self.say(text)
        self.active = faults
