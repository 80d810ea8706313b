"""The main job on real (or emulated) hardware: what ``powersteer run`` does.

:class:`HardwareWorld` is the :class:`powersteer.loop.World` of a UR robot (:class:`~powersteer.devices.ur.URRobot`)
and its sensor readers (:mod:`powersteer.devices.reader`); :class:`RunSession` is one run, the seed's start-up
and then the same loop as :func:`powersteer.sim.run_sim`, on the wall clock:

1. check the files the configuration names (``gravity.calibration_file``, ``probe_correction.file``) before
   any device is opened, then open and check every device, each failure a :class:`RunError` whose message
   names the device, the address and the fix: the sensors (first sample within ``run.first_sample_timeout_s``,
   measured rate within ``run.rate_tolerance`` of ``sensors.*_rate_hz``), then the robot (ur_rtde connect,
   robot mode RUNNING and safety mode NORMAL);
2. move to ``robot.home_tcp_pose`` (probe pointing down), only once the operator confirmed (``confirm``) —
   not at all in a dry run;
3. rebias there, hands off: the Robotiq's own zero first (``run.robotiq_zero``, SPEC §3.1), then the
   controller's ``bias.samples`` average with its stillness check, through the running loop (which sends
   zero speedL and so feeds the robot's watchdog);
4. arm, and run the loop at ``control.rate_hz`` until stopped: each cycle sleeps to its deadline on
   ``time.monotonic`` (a late cycle is an overrun and the schedule skips ahead rather than bursting); with
   ``run.phase_lock`` the deadlines are nudged so a wrist sample arrives ``run.phase_lead_s`` before a cycle
   (the rate stays fixed; it only shortens how long a sample waits to be used);
5. on a stop request (Ctrl-C/SIGTERM in the CLI, :meth:`RunSession.request_stop`), at ``seconds``, or on a
   fatal robot fault (protective stop, lost connection): speedStop, close the log, disconnect; write
   ``summary.json`` (and the plots) as ``sim`` does.

Sensor faults do not end the run: the controller's safety supervisor ramps the command to zero within
``safety.fault_stop_cycles`` and latches; the readers reconnect by themselves; motion resumes only after a
re-arm (:meth:`RunSession.rearm`, or Enter on the terminal in the CLI).

6. in-run rebias (:meth:`RunSession.rebias`, or ``r`` + Enter in the CLI): a sensor jump (``WRIST_JUMP`` /
   ``PROBE_JUMP``: a slipped zero, a knock) stays latched until both sensors are rebiased; the loop does it in
   place, at the current pose: motion stops first (disarmed, the slew-limited stop), then, once the robot is
   still (``analysis.stop_speed_mps``), the inputs are healthy and the tool is at the home orientation
   (``run.rebias_home_tilt_deg``) or a gravity calibration is loaded, the controller's ``bias.samples`` average
   with its stillness check (the same rebias as at start-up, through the gravity model); the jump clears, and
   motion stays off until the operator re-arms. The Robotiq's own zero is not sent in-run.

Operator input on the terminal (:func:`parse_operator_line`): Enter = re-arm, ``r`` or ``rebias`` + Enter =
rebias, anything else prints the keys.

``dry_run``: everything but motion: no home move, and every speedL the loop writes goes to the robot as a zero
twist (the would-be command is recorded in the log), which keeps ur_rtde's watchdog fed.

Timing figures kept per run (in the summary's ``loop`` section): the cycle period (mean, std, p99, max), overruns,
and the latency from a wrist sample's arrival (its reader's monotonic stamp) to the velocity command leaving the
process (just after ``speedL`` returns), split into the wait for the cycle and the cycle's own work.
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
from array import array
from collections import deque
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any, NamedTuple, TextIO

import numpy as np

from powersteer.config import Config, ConfigError, dump_toml
from powersteer.core.controller import Controller
from powersteer.core.frames import rotvec_to_matrix
from powersteer.core.types import FAULT_REASONS, Reason
from powersteer.devices.errors import DeviceError
from powersteer.devices.ur import RobotConnectionLost
from powersteer.loop import CollectorFreeze, ControlLoop
from powersteer.probe_check import ProbeCheckRefused, ProbeFollowMonitor, startup_probe_check  # issue 18

__all__ = ["HardwareWorld", "RunSession", "RunError", "EXIT_OK", "EXIT_STARTUP", "EXIT_USAGE", "EXIT_FAULT",
           "EXIT_INTERRUPTED", "default_wrist_spec", "percentiles", "OPERATOR_KEYS", "parse_operator_line",
           "tilt_from_home", "gravity_identified", "RebiasRefusal", "rebias_refusal"]

EXIT_OK = 0           # ran and stopped on request (or after --seconds)
EXIT_STARTUP = 1      # a start-up check refused (device missing, robot not ready, not confirmed, rebias refused)
EXIT_USAGE = 2        # a bad command line or configuration
EXIT_FAULT = 3        # the run ended on a fatal robot fault (protective stop, lost connection)
EXIT_INTERRUPTED = 130  # interrupted during start-up

_ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class RunError(RuntimeError):
    """A run could not start or had to end; ``str(exc)`` is the operator's message, ``code`` the exit code."""

    def __init__(self, message: str, code: int = EXIT_STARTUP) -> None:
        super().__init__(message)
        self.code = code


def default_wrist_spec(robot_host: str, cfg: Config) -> str:
    """The Robotiq stream through the UR controller: ``robotiq-tcp:<robot host>:<devices.robotiq_stream_port>``."""
    host = f"[{robot_host}]" if ":" in robot_host else robot_host
    return f"robotiq-tcp:{host}:{cfg.devices.robotiq_stream_port}"


def percentiles(x: Any, qs: tuple[float, ...] = (50.0, 90.0, 99.0)) -> dict[str, float | None]:
    """``{"p50": ..., ...}`` of ``x`` (None when empty)."""
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    return {f"p{q:g}": (float(np.percentile(a, q)) if a.size else None) for q in qs}


#: what the operator may type on the terminal while the loop runs
OPERATOR_KEYS = ("Enter = re-arm after a fault; r + Enter = rebias both sensors here (hands off the tool, "
                 "robot still); Ctrl-C = stop")


def parse_operator_line(line: str) -> str:
    """One line typed on the terminal -> ``"rearm"`` (an empty line: Enter), ``"rebias"`` (``r`` or ``rebias``,
    any case, surrounding blanks ignored) or ``"help"`` (anything else)."""
    s = line.strip().lower()
    if not s:
        return "rearm"
    if s in ("r", "rebias"):
        return "rebias"
    return "help"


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


class RebiasRefusal(NamedTuple):
    """Why an in-run rebias cannot run now: ``code`` is "fault", "moving" or "tilt"; ``message`` is the operator's."""

    code: str
    message: str


def _rebias_fault_refusal(faults: Any, probe_present: bool) -> RebiasRefusal | None:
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
    bad = _rebias_fault_refusal(faults, probe_present)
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


class HardwareWorld:
    """The loop's :class:`~powersteer.loop.World` over a robot driver and sensor readers.

    ``robot`` needs ``robot_state()``, ``speedl(twist, accel)``, ``speed_stop(decel)`` (a
    :class:`~powersteer.devices.ur.URRobot`); ``wrist``/``probe`` are started readers (``probe`` may be None).
    :attr:`t_sent` is the ``time.monotonic()`` just after the newest command returned and :attr:`sent` counts
    the commands of the current cycle (reset by :meth:`begin_cycle`).
    """

    def __init__(self, robot: Any, wrist: Any, probe: Any | None = None, *, dry_run: bool = False) -> None:
        self.robot = robot
        self.wrist = wrist
        self.probe = probe
        self.dry_run = bool(dry_run)
        self.t_sent = math.nan
        self.sent = 0
        self.commands_sent = 0

    def begin_cycle(self) -> None:
        self.sent = 0

    def robot_state(self) -> Any:
        return self.robot.robot_state()

    def poll_wrist(self) -> list:
        return self.wrist.poll()

    def poll_probe(self) -> list:
        return self.probe.poll() if self.probe is not None else []

    def speedl(self, twist_base: Any, accel: float) -> None:
        self.robot.speedl(_ZERO6 if self.dry_run else twist_base, accel)
        self.t_sent = time.monotonic()
        self.sent += 1
        self.commands_sent += 1

    def speed_stop(self, decel: float) -> None:
        self.robot.speed_stop(decel)
        self.t_sent = time.monotonic()
        self.sent += 1
        self.commands_sent += 1


class _Timing:
    """Per-cycle timing: periods, overruns and sample-to-command latency (compact arrays)."""

    def __init__(self) -> None:
        self.periods = array("d")
        self.latency = array("d")   # wrist sample arrival -> just after speedL returned
        self.wait = array("d")      # wrist sample arrival -> cycle start
        self.work = array("d")      # cycle start -> just after speedL returned
        self.overruns = 0
        self.max_late_s = 0.0
        self._t_prev: float | None = None
        self._win: list[float] = []

    def cycle(self, t: float) -> None:
        if self._t_prev is not None:
            p = t - self._t_prev
            self.periods.append(p)
            self._win.append(p)
        self._t_prev = t

    def window(self) -> tuple[float, float]:
        """Mean and std of the periods since the last call (s)."""
        w, self._win = self._win, []
        if not w:
            return math.nan, math.nan
        m = sum(w) / len(w)
        return m, math.sqrt(sum((x - m) ** 2 for x in w) / len(w))

    def summary(self) -> dict[str, Any]:
        per = np.asarray(self.periods) * 1e3
        out: dict[str, Any] = {
            "overruns": self.overruns,
            "max_late_ms": round(self.max_late_s * 1e3, 3),
            "period_mean_ms": float(per.mean()) if per.size else None,
            "period_std_ms": float(per.std()) if per.size else None,
            "period_p99_ms": float(np.percentile(per, 99)) if per.size else None,
            "period_max_ms": float(per.max()) if per.size else None,
            "latency_samples": len(self.latency),
        }
        for name, arr in (("latency", self.latency), ("wait", self.wait), ("work", self.work)):
            for k, v in percentiles(np.asarray(arr) * 1e3).items():
                out[f"{name}_{k}_ms"] = v
        return out


def _fmt_faults(reasons: Any) -> str:
    return ", ".join(sorted(r.value for r in reasons)) or "-"


class RunSession:
    """One run of the main job on hardware; see the module docstring.

    ``confirm``: asked once before the home move with the question text; returns True to go ahead. ``None``
    means nobody can be asked (no terminal): the run refuses to move unless ``yes``. ``on_armed`` is called (in
    the loop thread) right after arming. ``operator_input``: a stdin reader thread turns each line into a request
    (the CLI on a terminal; :func:`parse_operator_line`): Enter re-arms, ``r`` + Enter rebiases. Messages and the
    status line go to ``stream``.
    """

    def __init__(
        self,
        cfg: Config,
        robot_host: str,
        *,
        wrist: str | None = None,
        probe: str = "variense",
        out_dir: str | Path | None = None,
        dry_run: bool = False,
        yes: bool = False,
        seconds: float | None = None,
        confirm: Callable[[str], bool] | None = None,
        on_armed: Callable[[], None] | None = None,
        operator_input: bool = False,
        stream: TextIO | None = None,
        status_tty: bool | None = None,
        plots: bool = True,
        label: str = "run",
        wrap_world: Callable[[Any, Any], Any] | None = None,
    ) -> None:
        if not isinstance(cfg, Config):
            raise ValueError(f"RunSession needs a powersteer.config.Config, got {type(cfg).__name__}")
        if not robot_host:
            raise ValueError("RunSession: the robot host is empty; pass --robot HOST (the robot's IP address)")
        if seconds is not None and not (math.isfinite(seconds) and seconds > 0):
            raise ValueError(f"--seconds must be a positive number of seconds, got {seconds!r}")
        self.cfg = cfg
        self.host = robot_host
        self.wrist_spec = wrist or default_wrist_spec(robot_host, cfg)
        self.probe_spec = probe
        self.out = Path(out_dir) if out_dir is not None else Path("runs") / (
            f"{datetime.now().strftime('%Y%m%d-%H%M%S')}-{label}")
        self.dry_run = bool(dry_run)
        self.yes = bool(yes)
        self.seconds = seconds
        self.confirm = confirm
        self.on_armed = on_armed
        self.operator_input = operator_input
        self.stream = stream if stream is not None else sys.stderr
        self.status_tty = self.stream.isatty() if status_tty is None else bool(status_tty)
        self.plots = plots
        self.label = label
        #: ``wrap_world(world, session)`` -> the World the loop uses (e.g. a :class:`powersteer.faults.FaultWorld`)
        self.wrap_world = wrap_world

        self.messages: list[str] = []
        self.summary: dict[str, Any] | None = None
        self.exit_code: int | None = None
        self._collector = CollectorFreeze()
        self.exit_reason = ""
        self.armed = threading.Event()
        self.timing = _Timing()
        self.robot: Any = None
        self.wrist: Any = None
        self.probe: Any = None
        self.world: HardwareWorld | None = None
        self.controller: Controller | None = None
        self.loop: ControlLoop | None = None
        self.recorder: Any = None
        self.t_armed: float | None = None
        self.t_end: float | None = None
        #: each reader's sample count when the run armed and when the loop ended (the armed window's rate)
        self._samples_armed: dict[str, int] = {}
        self._samples_end: dict[str, int] = {}
        self._rate_at_stop: dict[str, float] = {}  # each reader's last-window rate, just before it was stopped
        self._stop = threading.Event()
        self._rearm_req = threading.Event()
        self._rearm_done = threading.Condition()
        self._rearm_result: bool | None = None
        self._rearm_gen = 0
        self._rebias_req = threading.Event()
        self._rebias_done = threading.Condition()
        self._rebias_result: bool | None = None
        self._rebias_gen = 0
        #: the operator's message of the last in-run rebias (its result or why it was refused)
        self.rebias_message: str | None = None
        self._rb_phase: str | None = None       # None, "stopping" (waiting for stillness) or "averaging"
        self._rb_until = 0.0                     # the phase's deadline (time.monotonic)
        self._rb_before: tuple[np.ndarray, np.ndarray] | None = None
        self._rb_jump: Reason | None = None      # the sensor jump latched when the average began
        self._notes: deque[str] = deque()        # messages from other threads, said by the loop thread
        self._next_deadline = 0.0
        self._active: frozenset[Reason] = frozenset()
        self._healthy_note = False
        self._status_next = 0.0
        self._status_len = 0
        self._probe_follow: Any = None           # issue 18: powersteer.probe_check.ProbeFollowMonitor (a load cell)

    # ------------------------------------------------------------------ control from other threads
    def request_stop(self) -> None:
        """Stop the run (thread- and signal-safe): speedStop, close the log, disconnect."""
        self._stop.set()

    def rearm(self, timeout_s: float = 2.0) -> bool:
        """Ask the loop to re-arm after a fault; True if it did (False: a fault is still present, or no loop)."""
        with self._rearm_done:
            gen = self._rearm_gen
            self._rearm_req.set()
            ok = self._rearm_done.wait_for(lambda: self._rearm_gen != gen, timeout_s)
            return bool(ok and self._rearm_result)

    def rebias(self, timeout_s: float | None = None) -> bool:
        """Ask the running loop to rebias both sensors at the current pose; True if new offsets were applied.

        Thread-safe, like :meth:`rearm`. The loop's thread does the work inside its cycles, the command zero
        throughout: if the controller is armed it is disarmed first (motion stops under the safety block's slew
        limit); then, once the robot is still and the inputs are healthy (waited for up to
        ``run.rebias_settle_timeout_s``), and the tool is at the home orientation or a gravity calibration is
        loaded (:func:`rebias_refusal`), the controller averages ``bias.samples`` readings of each sensor with its
        stillness check, each wrist reading minus the gravity model's wrench at its pose (the start-up's rebias,
        :meth:`~powersteer.core.controller.Controller.start_rebias`). A refusal (moving, a fault, tilted without a
        gravity calibration, a hand on the tool) keeps the old offsets, and so does an average that a fault
        interrupts or that does not finish within the averaging's time-out (it is cancelled:
        :meth:`~powersteer.core.controller.Controller.cancel_rebias`); :attr:`rebias_message` and the operator's
        messages say why and what to do.

        The Robotiq's own zero command is not sent in-run: it zeroes the raw reading at the current orientation,
        weight included, which the gravity model (zeroed at home) does not expect; the software average through
        the model is enough. After a success a latched sensor jump is cleared, but motion stays off until
        :meth:`rearm`, as after any fault. ``timeout_s`` (default: the settle time, the averaging's time-out and
        one more settle time) bounds the wait; the loop answers by its own deadlines. False at once when no loop
        is running (before arming, after the end).
        """
        if timeout_s is None:
            timeout_s = 2.0 * self.cfg.run.rebias_settle_timeout_s + self._rebias_timeout_s()
        with self._rebias_done:
            if self.t_armed is None or self._stop.is_set():
                self.rebias_message = "no running loop to rebias (the run has not armed yet, or it has ended)"
                return False
            gen = self._rebias_gen
            self._rebias_req.set()
            ok = self._rebias_done.wait_for(lambda: self._rebias_gen != gen, timeout_s)
            return bool(ok and self._rebias_result)

    def _rebias_timeout_s(self) -> float:
        """How long the controller's average may take: ``run.rebias_timeout_factor`` x ``bias.samples`` at the
        slower sensor's rate, plus ``run.first_sample_timeout_s``."""
        cfg = self.cfg
        slow = min([cfg.sensors.wrist_rate_hz] + ([cfg.sensors.probe_rate_hz] if self.probe is not None else []))
        return cfg.run.rebias_timeout_factor * cfg.bias.samples / slow + cfg.run.first_sample_timeout_s

    # ------------------------------------------------------------------ output
    def say(self, text: str) -> None:
        """A message for the operator (its own line, above the status line)."""
        self.messages.append(text)
        s = self.stream
        if self.status_tty and self._status_len:
            s.write("\r" + " " * self._status_len + "\r")
            self._status_len = 0
        s.write(f"powersteer run: {text}\n")
        s.flush()

    # ------------------------------------------------------------------ the run
    def run(self) -> int:
        """Start up, run, shut down. Returns the exit code; never raises for device or operator problems."""
        wall0 = time.monotonic()
        try:
            self._startup()
            self._main_loop()
        except RunError as exc:
            self.exit_code = exc.code
            self.exit_reason = str(exc)
            self.say(str(exc))
        except KeyboardInterrupt:
            self.exit_code = EXIT_INTERRUPTED if self.t_armed is None else EXIT_OK
            self.exit_reason = "interrupted"
            self.say("interrupted")
        finally:
            self._shutdown()
            self._collector.release()
        if self.exit_code is None:
            self.exit_code = EXIT_OK
        if self.recorder is not None:
            try:
                self._write_summary(time.monotonic() - wall0)
            except Exception as exc:  # noqa: BLE001 - the run is over; say why the summary is missing
                self.say(f"could not write the summary: {type(exc).__name__}: {exc}")
        return self.exit_code

    # ------------------------------------------------------------------ start-up
    def _check_stop(self) -> None:
        if self._stop.is_set():
            raise RunError("stopped during start-up; nothing was armed", EXIT_INTERRUPTED)

    def _load_files(self) -> Config:
        """Apply ``gravity.calibration_file`` (the tool's gravity parameters come from it, as in sim) and build
        the controller with ``probe_correction.file`` (SPEC §4); a missing or bad file is a usage error. Says
        which calibration was loaded. Returns the effective configuration (also :attr:`cfg`)."""
        from powersteer.calibrate import apply_calibration
        from powersteer.correction.io import attach_probe_correction

        try:
            cfg = self.cfg = apply_calibration(self.cfg)
        except ConfigError as exc:
            raise RunError(str(exc), EXIT_USAGE) from None
        g = cfg.gravity
        if g.calibration_file and g.model != "none":
            c = ", ".join(f"{1e3 * float(x):.1f}" for x in g.com_m)
            self.say(f"gravity calibration loaded from {g.calibration_file} (gravity.calibration_file): model "
                     f"{g.model}, tool mass {g.mass_kg:.3f} kg, centre of mass ({c}) mm in the sensor frame")
        spec = self.probe_spec.strip()
        kind = spec.partition(":")[0] if spec != "none" else "variense"
        self.controller = Controller(cfg, probe_sensor="loadcell" if kind == "loadcell" else "variense")
        try:
            attach_probe_correction(self.controller, cfg)
        except ValueError as exc:
            raise RunError(str(exc), EXIT_USAGE) from None
        if cfg.probe_correction.file:
            self.say(f"probe correction loaded from {cfg.probe_correction.file} (probe_correction.file)")
        return cfg

    def _startup(self) -> None:
        cfg = self.cfg
        from powersteer.devices.reader import open_probe, open_wrist

        if not self.dry_run and not self.yes and self.confirm is None:
            raise RunError("refusing to move the robot to the home pose without confirmation: there is no terminal "
                           "to ask on. Pass --yes to confirm the move, or --dry-run to run without motion")
        # -- the files the configuration names, before any device is opened: a missing or bad one is said at once
        cfg = self._load_files()
        try:
            self.wrist = open_wrist(self.wrist_spec, cfg)
            self.probe = open_probe(self.probe_spec, cfg)
        except ValueError as exc:
            raise RunError(str(exc), EXIT_USAGE) from None
        readers = [("wrist", self.wrist_spec, self.wrist, cfg.sensors.wrist_rate_hz)]
        if self.probe is not None:
            readers.append(("probe", self.probe_spec, self.probe, cfg.sensors.probe_rate_hz))
        for role, spec, r, _ in readers:
            dev = getattr(r, "device", None)
            if dev is not None and not os.path.exists(dev):
                alt = " or pass --probe none" if role == "probe" else ""
                raise RunError(f"{role} sensor {spec}: no device at {dev}; is the sensor plugged in? (USB serial "
                               f"devices appear as /dev/ttyACM* or /dev/ttyUSB*; check the path{alt})")
        self.say(f"sensors: wrist {self.wrist_spec}, probe {self.probe_spec}")
        for _, _, r, _ in readers:
            r.start()
        # -- first samples, then the measured rates
        rc = cfg.run
        deadline = time.monotonic() + rc.first_sample_timeout_s
        firsts = []
        for role, spec, r, _ in readers:
            while r.latest() is None and time.monotonic() < deadline:
                self._check_stop()
                time.sleep(0.01)
            if r.latest() is None:
                why = r.last_error or f"nothing received from {r.address}"
                raise RunError(f"{role} sensor {spec}: no sample within {rc.first_sample_timeout_s:.1f} s "
                               f"(run.first_sample_timeout_s): {_sentence(why)} Is it powered, connected and "
                               "streaming?")
            firsts.append(r.latest().t)
        t_rate = max(firsts) + cfg.devices.reader_rate_window_s
        while time.monotonic() < t_rate:
            self._check_stop()
            time.sleep(0.02)
        for role, spec, r, nominal in readers:
            rate = r.rate_hz()
            if abs(rate - nominal) > rc.rate_tolerance * nominal:
                raise RunError(
                    f"{role} sensor {spec}: streams at {rate:.1f} Hz, configured sensors.{role}_rate_hz = "
                    f"{nominal:g} Hz (allowed ±{100 * rc.rate_tolerance:.0f} %, run.rate_tolerance). Check the "
                    f"sensor's output rate, or set sensors.{role}_rate_hz to what it really sends"
                    + (f" (last problem: {r.last_error})" if r.last_error else ""))
            self.say(f"{role} sensor ok: {rate:.0f} Hz")
        # -- the log and the controller (built before the robot connects: its watchdog runs from then on)
        self._check_stop()
        from powersteer.record import Recorder

        self.out.mkdir(parents=True, exist_ok=True)
        # the effective configuration: after the calibration file's gravity parameters were applied
        self.recorder = Recorder(self.out / "log.mcap", metadata={
            "scenario": self.label, "world": "hardware", "robot": self.host, "wrist": self.wrist_spec,
            "probe": self.probe_spec, "dry_run": self.dry_run, "config_toml": dump_toml(cfg),
        }, config=cfg.record)
        # -- the robot. From its connection on, its RTDE watchdog runs (devices.ur_watchdog_min_hz: 0.1 s without a
        # command or kick stops the control script): the set-up's objects go out of the garbage collector's walks
        # (in a long-lived process a full collection outlasted the watchdog); released when the run ends
        from powersteer.devices.ur import URRobot

        self._collector.freeze()
        self._check_stop()
        try:
            self.robot = URRobot(self.host, cfg)
            st = self.robot.robot_state()
        except DeviceError as exc:
            modes = _dashboard_modes(self.host, cfg)
            if modes is not None and (modes[0] != "RUNNING" or modes[1] != "NORMAL"):
                raise RunError(self._not_ready(f"robot mode {modes[0]}, safety mode {modes[1]}; {exc}")) from None
            raise RunError(f"{exc}") from None
        if not st.running:
            raise RunError(self._not_ready(st.status))
        self.say(f"robot ok: {self.host}, URControl {'.'.join(map(str, self.robot.version or ()))}, "
                 f"RTDE {self.robot.frequency_hz:g} Hz")
        self.world = HardwareWorld(self.robot, self.wrist, self.probe, dry_run=self.dry_run)
        if self.wrap_world is not None:
            self.world = self.wrap_world(self.world, self)
        self.loop = ControlLoop(cfg, self.controller, self.world, self.recorder)
        # -- home
        home = list(cfg.robot.home_tcp_pose)
        if self.dry_run:
            self.say("dry run: no motion; rebias at the current pose, the loop's commands are recorded, zero "
                     "speedL is sent")
        else:
            dist = float(np.linalg.norm(np.asarray(st.tcp_pose[:3]) - np.asarray(home[:3])))
            question = (f"move the robot at {self.host} to the home pose {_fmt_vec(home)} (probe pointing down, "
                        f"{100 * dist:.1f} cm away, at {cfg.run.home_speed_mps * 100:g} cm/s)?")
            if not self.yes:
                if not self._ask(question):
                    raise RunError("home move not confirmed; nothing moved")
            else:
                self.say(question.replace("?", ": confirmed by --yes"))
            try:
                self.robot.movel(home, cfg.run.home_speed_mps, cfg.run.home_accel_mps2)
            except DeviceError as exc:
                raise RunError(f"home move failed: {exc}") from None
        # -- issue 18 (powersteer.probe_check): a load cell is pressed against the wrist before the rebias; the
        # in-run cross-check is fed by _tick
        if self.controller.probe_sensor == "loadcell" and self.probe is not None:
            self._probe_follow = ProbeFollowMonitor.from_config(cfg)
            try:
                startup_probe_check(cfg, self.robot, self.wrist, self.probe, say=self.say,
                                    event=lambda text: self.loop.event(time.monotonic(), text),
                                    check_stop=self._check_stop, dry_run=self.dry_run,
                                    confirm=None if self.yes else self._ask)
            except ProbeCheckRefused as exc:
                raise RunError(str(exc)) from None
            except DeviceError as exc:
                raise RunError(f"probe check: {exc}", EXIT_FAULT) from None
        # -- rebias: the Robotiq's own zero, then the controller's average (hands off)
        self.say("rebias: hands off the tool, robot still")
        self.loop.event(time.monotonic(), "rebias: hands off, robot still")
        if cfg.run.robotiq_zero:
            self._robotiq_zero()
        self.controller.start_rebias(probe=self.probe is not None)
        timeout = self._rebias_timeout_s()
        t_stop = time.monotonic() + timeout
        self._next_deadline = time.monotonic()
        while self.controller.rebiasing:
            self._check_stop()
            if time.monotonic() > t_stop:
                raise RunError(f"rebias did not finish within {timeout:.1f} s: the sensors stopped sending? "
                               f"(wrist: {self.wrist.last_error or 'no error'})")
            self._tick(rebias=True)
        rb = self.controller.last_rebias
        self.loop.event(time.monotonic(), f"rebias: {rb.message}")
        if not rb.applied:
            raise RunError(f"rebias refused ({rb.message}): keep hands off the tool and the robot still, then "
                           "run again")
        self.say(f"rebias: {rb.message}")
        if not self.controller.arm():
            raise RunError("the controller refused to arm (a fault is latched: "
                           f"{_fmt_faults(self._active)}); check the devices and run again")
        self.t_armed = time.monotonic()
        self._samples_armed = self._sample_counts()
        self.loop.event(self.t_armed, "armed")
        self.armed.set()
        self.say("armed: hand guiding on. " + (f"Keys: {OPERATOR_KEYS}" if self.operator_input else "Ctrl-C stops"))
        if self.on_armed is not None:
            self.on_armed()

    def _not_ready(self, status: str) -> str:
        return (f"ur: the robot at {self.host} is not ready ({status}); it must be in robot mode RUNNING with "
                "safety mode NORMAL: power it on and release the brakes, clear a protective stop on the teach "
                "pendant (or dashboard 'unlock protective stop'), then run again")

    def _ask(self, question: str) -> bool:
        """Ask ``confirm`` in a thread while feeding the robot's watchdog."""
        answer: list[bool] = []

        def ask() -> None:
            try:
                answer.append(bool(self.confirm(question)))  # type: ignore[misc]
            except (EOFError, OSError, KeyboardInterrupt):
                answer.append(False)

        th = threading.Thread(target=ask, name="confirm", daemon=True)
        th.start()
        self._keepalive_until(lambda: bool(answer))
        return answer[0]

    def _keepalive_until(self, done: Callable[[], bool], timeout_s: float = math.inf) -> None:
        """Read the robot state (which kicks its watchdog) every half watchdog period until ``done()``."""
        dt = 0.5 / self.cfg.devices.ur_watchdog_min_hz
        t_end = time.monotonic() + timeout_s
        while not done() and time.monotonic() < t_end:
            self._check_stop()
            if self.robot is not None:
                try:
                    self.robot.robot_state()
                except DeviceError as exc:
                    raise RunError(f"{exc}", EXIT_FAULT) from None
            time.sleep(dt)

    def _robotiq_zero(self) -> None:
        zero = getattr(self.wrist, "zero", None)
        if zero is None:
            return
        try:
            zero()
        except DeviceError as exc:
            self.say(f"wrist zero command failed ({exc}); the software rebias alone removes the offset")
            return
        # samples in flight were measured before the zero: wait for two newer ones and drop everything so far
        t0 = time.monotonic()
        n_after = [0]

        def two_new() -> bool:
            n_after[0] += sum(1 for s in self.wrist.poll() if s.t > t0)
            return n_after[0] >= 2

        self._keepalive_until(two_new, self.cfg.run.first_sample_timeout_s)
        if self.probe is not None:
            self.probe.poll()
        self.say("wrist sensor zeroed (its own zero command)")

    # ------------------------------------------------------------------ the loop
    def _main_loop(self) -> None:
        t_end = math.inf if self.seconds is None else self.t_armed + self.seconds
        if self.operator_input:
            threading.Thread(target=self._stdin_reader, name="operator-input", daemon=True).start()
        try:
            while not self._stop.is_set():
                if time.monotonic() >= t_end:
                    break
                self._tick()
        finally:  # also when a fatal fault ends the loop: the armed window is in the summary
            self.t_end = time.monotonic()
            self._samples_end = self._sample_counts()

    def _sample_counts(self) -> dict[str, int]:
        return {role: r.stats.samples for role, r in (("wrist", self.wrist), ("probe", self.probe)) if r is not None}

    def _stdin_reader(self) -> None:
        while not self._stop.is_set():
            try:
                line = sys.stdin.readline()
            except (OSError, ValueError):
                return
            if not line:
                return
            self._operator_line(line)

    def _operator_line(self, line: str) -> None:
        """One typed line -> a re-arm or rebias request, or the keys (said by the loop thread)."""
        action = parse_operator_line(line)
        if action == "rearm":
            self._rearm_req.set()
        elif action == "rebias":
            self._rebias_req.set()
        else:
            self._notes.append(f"unknown input {line.strip()[:40]!r}. Keys: {OPERATOR_KEYS}")

    def _tick(self, rebias: bool = False) -> None:
        """Sleep to the next deadline, run one loop cycle, handle faults, re-arm requests and the status."""
        cfg, loop, world, tm = self.cfg, self.loop, self.world, self.timing
        period = cfg.control.period_s
        now = time.monotonic()
        if now < self._next_deadline:
            time.sleep(self._next_deadline - now)
        t = time.monotonic()
        tm.max_late_s = max(tm.max_late_s, t - self._next_deadline)
        tm.cycle(t)
        world.begin_cycle()
        wrist_before = loop.wrist
        try:
            cmd = loop.step(t)
        except RobotConnectionLost as exc:
            raise RunError(str(exc), EXIT_FAULT) from None
        except DeviceError as exc:
            raise RunError(f"{exc}. The run ends (the robot's watchdog stops it if it still runs)",
                           EXIT_FAULT) from None
        w = loop.wrist
        if w is not None and w is not wrist_before:
            slack = t - w.t
            if world.sent:
                tm.latency.append(world.t_sent - w.t)
                tm.wait.append(slack)
                tm.work.append(world.t_sent - t)
            if cfg.run.phase_lock and 0.0 <= slack < 2.0 * period:
                e = slack - cfg.run.phase_lead_s
                if e > 0.5 * period:
                    e -= period
                self._next_deadline -= cfg.run.phase_gain * e
        # faults
        st = loop.state
        if st is not None and not st.running:
            raise RunError(f"ur: the robot at {self.host} stopped ({st.status}); the run ends. Clear the stop on "
                           "the teach pendant and run again", EXIT_FAULT)
        faults = frozenset(r for r in cmd.reasons if (r in FAULT_REASONS or r is Reason.PROBE_STALE)
                           and not loop.no_sample_yet(r))
        self._announce_faults(faults, t)
        if self._probe_follow is not None and self.t_armed is not None:  # issue 18: the load cell follows the wrist
            note = self._probe_follow.observe(t, self.controller, loop.state, loop.wrist)
            if note is not None:
                loop.event(t, note)
                self.say(note)
        while self._notes:
            self.say(self._notes.popleft())
        if self.t_armed is not None:
            self._rebias_tick(t, cmd, faults)
            latched = self.controller.safety.latched
            if latched and not faults and not self._healthy_note and self._rb_phase is None:
                self.say("all inputs healthy again; motion stays off until you re-arm"
                         + (" (press Enter)" if self.operator_input else ""))
                self._healthy_note = True
            if self._rearm_req.is_set():
                self._rearm_req.clear()
                jump = self.controller.safety.jump
                ok = self._rb_phase is None and self.controller.arm()
                if ok:
                    self._healthy_note = False
                    loop.event(t, "re-armed")
                    self.say("re-armed: hand guiding on")
                elif self._rb_phase is not None:
                    self.say("cannot re-arm during the rebias; re-arm after its result")
                elif jump is not None:
                    self.say(f"cannot re-arm yet: {jump.value} is latched until both sensors are rebiased: hands "
                             "off the tool, then " + ("r + Enter" if self.operator_input else "rebias()"))
                else:
                    self.say(f"cannot re-arm yet: {_fmt_faults(faults) if faults else 'the stop ramp is running'}")
                with self._rearm_done:
                    self._rearm_result = ok
                    self._rearm_gen += 1
                    self._rearm_done.notify_all()
        if t >= self._status_next:
            self._status(cmd, t, rebias or self._rb_phase is not None)
            self._status_next = t + (cfg.run.status_interval_s if self.status_tty else 1.0)
        # schedule
        self._next_deadline += period
        now = time.monotonic()
        if now > self._next_deadline:
            tm.overruns += 1
            self._next_deadline += math.ceil((now - self._next_deadline) / period) * period

    # ------------------------------------------------------------------ in-run rebias (the loop's thread)
    def _rebias_tick(self, t: float, cmd: Any, faults: frozenset[Reason]) -> None:
        """One cycle of the in-run rebias (see :meth:`rebias`): a new request, waiting for stillness, averaging."""
        ctl, loop, cfg = self.controller, self.loop, self.cfg
        if self._rebias_req.is_set():
            self._rebias_req.clear()
            if self._rb_phase is None:
                armed = ctl.armed
                if armed:
                    ctl.disarm()   # the command goes to zero under the safety block's slew limit
                loop.event(t, "rebias requested" + (" while armed: stopping first" if armed else ""))
                self.say("rebias requested: hands off the tool" + ("; stopping motion first" if armed else ""))
                self._rb_phase = "stopping"
                self._rb_until = t + cfg.run.rebias_settle_timeout_s
            else:
                self.say("a rebias is already running; wait for its result")
        phase = self._rb_phase
        if phase == "stopping":
            st = loop.state
            if st is not None:
                tw = st.tcp_twist
                v = math.sqrt(float(tw[0]) ** 2 + float(tw[1]) ** 2 + float(tw[2]) ** 2)
                w = math.sqrt(float(tw[3]) ** 2 + float(tw[4]) ** 2 + float(tw[5]) ** 2)
                tilt = tilt_from_home(cfg, st.tcp_pose)
            else:
                v = w = tilt = math.nan
            refusal = rebias_refusal(cfg, faults=faults, speed_mps=v, angular_speed_rps=w, tilt_rad=tilt,
                                     gravity_identified=gravity_identified(cfg), probe_present=self.probe is not None)
            if refusal is None and not any(cmd.twist_list()):
                self._rb_before = (ctl.wrist_offset.copy(), ctl.probe_offset.copy())
                self._rb_jump = ctl.safety.jump
                ctl.start_rebias(probe=self.probe is not None)
                self._rb_phase = "averaging"
                self._rb_until = t + self._rebias_timeout_s()
                loop.event(t, f"rebias: averaging {cfg.bias.samples} samples per sensor; robot at {v * 1e3:.3f} mm/s, "
                              f"{w:.4f} rad/s, tilt {math.degrees(tilt):.2f} deg from home; hands off")
                self.say(f"rebias: averaging {cfg.bias.samples} samples per sensor; keep hands off the tool")
            elif refusal is not None and (refusal.code == "tilt" or t >= self._rb_until):
                self._rebias_finish(t, False, refusal.message)
            elif t >= self._rb_until:
                self._rebias_finish(t, False, "rebias refused: the command did not come to zero within "
                                    f"{cfg.run.rebias_settle_timeout_s:g} s (run.rebias_settle_timeout_s); "
                                    "rebias again (r + Enter)")
        elif phase == "averaging":
            bad = _rebias_fault_refusal(faults, self.probe is not None)
            if ctl.rebiasing and bad is not None:
                # a fault while averaging (a dropout, a stale robot state): the readings around it are not one
                # still, hands-off set; the average is abandoned and the old offsets kept
                ctl.cancel_rebias()
                self._rebias_finish(t, False, "rebias cancelled: " + bad.message.removeprefix("rebias refused: ")
                                    + ". The old offsets are kept"
                                    + (f" and {ctl.safety.jump.value} stays latched" if ctl.safety.jump else ""))
            elif not ctl.rebiasing:
                rb = ctl.last_rebias
                if rb.applied:
                    w0, p0 = self._rb_before
                    dw, dp = ctl.wrist_offset - w0, ctl.probe_offset - p0
                    loop.event(t, f"rebias offsets: wrist {_fmt_vec(ctl.wrist_offset)} (change {_fmt_vec(dw)}), "
                                  f"probe {_fmt_vec(ctl.probe_offset)} (change {_fmt_vec(dp)})")
                    if ctl.safety.latched:
                        self._healthy_note = True   # said here: motion stays off until the re-arm
                    self._rebias_finish(t, True, (
                        f"rebias done ({rb.message}): wrist offset changed by {_fmt_vec(dw)} N, N·m; probe by "
                        f"{_fmt_vec(dp)} N" + (f"; the {self._rb_jump.value} latch is cleared" if self._rb_jump else "")
                        + ". Motion stays off until you re-arm" + (" (press Enter)" if self.operator_input else "")),
                        event=f"rebias: {rb.message}")
                else:
                    self._rebias_finish(t, False, (
                        f"rebias refused ({rb.message}): a hand on the tool, or the tool moving? The old offsets "
                        "are kept" + (f" and {ctl.safety.jump.value} stays latched" if ctl.safety.jump else "")
                        + ". Take your hands off the tool, keep the robot still, then rebias again (r + Enter)"),
                        event=f"rebias: {rb.message}")
            elif t >= self._rb_until:
                ctl.cancel_rebias()
                why = self.wrist.last_error or "no error"
                self._rebias_finish(t, False, (
                    f"rebias cancelled: not finished within {self._rebias_timeout_s():.1f} s (the sensors stopped "
                    f"sending? wrist: {why}); the old offsets are kept. Rebias again (r + Enter)"),
                    event="rebias timed out waiting for samples: cancelled")

    def _rebias_finish(self, t: float, ok: bool, message: str, event: str | None = None) -> None:
        self.loop.event(t, event if event is not None else ("rebias done" if ok else message))
        self.say(message)
        self._rb_phase = None
        self._rebias_answer(ok, message)

    def _rebias_answer(self, ok: bool, message: str) -> None:
        with self._rebias_done:
            self.rebias_message = message
            self._rebias_result = ok
            self._rebias_gen += 1
            self._rebias_done.notify_all()

    def _announce_faults(self, faults: frozenset[Reason], t: float) -> None:
        """The operator's message for each fault (and the stale probe) new in this cycle; ``faults`` become the
        active ones (the status line's). A probe lost in contact is said once, as the fault it is: its stale
        probe's warning ('contact compensation ... off') is not said with it."""
        for r in sorted(faults - self._active, key=lambda r: r.value):
            if r is Reason.PROBE_STALE and Reason.PROBE_LOST_IN_CONTACT in faults:
                continue
            self._fault_message(r, t)
        self._active = faults

    def _fault_message(self, r: Reason, t: float) -> None:
        cfg = self.cfg
        if r is Reason.WRIST_STALE:
            w = self.loop.wrist
            age = (t - w.t) if w is not None else math.inf
            why = self.wrist.last_error
            self.say(f"FAULT wrist sensor {self.wrist_spec}: no sample for {age * 1e3:.0f} ms (safety.wrist_stale_s "
                     f"= {cfg.safety.wrist_stale_s * 1e3:g} ms): the command ramps to zero, the robot stops. "
                     + (f"Last problem: {why}. " if why else "")
                     + "The reader reconnects by itself; re-arm once the sensor is back")
        elif r is Reason.PROBE_STALE:
            if self.probe is None:
                return
            kind = "FAULT" if cfg.safety.require_probe else "warning"
            self.say(f"{kind} probe sensor {self.probe_spec}: stale (safety.probe_stale_s = "
                     f"{cfg.safety.probe_stale_s * 1e3:g} ms): "
                     + ("the robot stops" if cfg.safety.require_probe
                        else "contact compensation and the contact fixture are off until it is back"))
        elif r is Reason.PROBE_LOST_IN_CONTACT:
            p = self.loop.probe
            age = (t - p.t) if p is not None else math.inf
            how = (f"no sample for {age * 1e3:.0f} ms" if age > cfg.safety.probe_stale_s else
                   f"its readings froze ({cfg.safety.frozen_samples} identical readings while the robot moved, "
                   "safety.frozen_samples)")
            why = self.probe.last_error if self.probe is not None else None
            self.say(f"FAULT probe sensor {self.probe_spec}: {how} (safety.probe_stale_s = "
                     f"{cfg.safety.probe_stale_s * 1e3:g} ms) while the probe touched the patient (its last reading "
                     f"was at or above the contact force, fixture.engage_force_n = {cfg.fixture.engage_force_n:g} N). "
                     "Without it the contact compensation, the contact fixture and the probe-force limit are blind, "
                     "so the robot stopped (safety.probe_lost_in_contact_stops). "
                     + (f"Last problem: {_sentence(why)} " if why else "")
                     + "Check the probe sensor's cable; the reader reconnects by itself. Once the probe streams "
                     "again, re-arm" + (" (press Enter)" if self.operator_input else "")
                     + " and guide the probe off or along the patient as before")
        elif r is Reason.ROBOT_STALE:
            self.say(f"FAULT robot state from {self.host} is older than {cfg.safety.robot_stale_s * 1e3:g} ms "
                     "(safety.robot_stale_s): stopping; re-arm once the robot streams again")
        elif r is Reason.WRIST_FORCE_LIMIT:
            self.say(f"FAULT wrist force above {cfg.safety.wrist_force_limit_n:g} N (safety.wrist_force_limit_n): "
                     "a collision or a sensor fault? stopped; re-arm to resume")
        elif r is Reason.NAN_INPUT:
            self.say("FAULT a NaN/inf reached the controller (a sensor or robot value): stopped; re-arm to resume")
        elif r is Reason.SENSOR_SATURATED:
            self.say(f"FAULT a sensor reads at its range (safety.wrist_range_n = {cfg.safety.wrist_range_n:g} N, "
                     f"wrist_range_nm = {cfg.safety.wrist_range_nm:g} N·m, probe_range_n = "
                     f"{cfg.safety.probe_range_n:g} N): the true force is unknown; stopped. Check the load and the "
                     "sensor, then re-arm")
        elif r in (Reason.WRIST_JUMP, Reason.PROBE_JUMP):
            which = "wrist" if r is Reason.WRIST_JUMP else "probe"
            how = ("type r + Enter to rebias here, then Enter to re-arm" if self.operator_input
                   else "rebias here (RunSession.rebias), then re-arm")
            self.say(f"FAULT the {which} sensor's reading stepped without a hand that could explain it (a slipped "
                     "zero, a knock on the sensor, or the two sensors disagreeing; safety.jump_*): stopped. Take "
                     f"the hand off the tool, {how}; a re-arm alone is refused until the rebias")
        elif r is Reason.ROBOT_FAULT:
            pass  # the run ends right after with the robot's status

    def _status(self, cmd: Any, t: float, rebias: bool) -> None:
        st = self.loop.state
        f = cmd.hand_wrench_base
        fh = math.sqrt(float(f[0]) ** 2 + float(f[1]) ** 2 + float(f[2]) ** 2)
        v = st.tcp_twist if st is not None else np.zeros(6)
        speed = math.sqrt(float(v[0]) ** 2 + float(v[1]) ** 2 + float(v[2]) ** 2)
        mode = "RUNNING" if st is not None and st.running else (st.status if st is not None else "no state")
        m, s = self.timing.window()
        state = "rebias" if rebias else ("armed" if self.controller.armed else "STOPPED")
        line = (f"[{state}] |F_hand| {fh:5.2f} N  |v| {speed * 1e3:6.1f} mm/s  robot {mode}  "
                f"period {_ms(m)}±{_ms(s)} ms  overruns {self.timing.overruns}  "
                f"faults {_fmt_faults(self._active)}")
        if self.dry_run:
            line += "  (dry run)"
        out = self.stream
        if self.status_tty:
            out.write("\r" + line.ljust(self._status_len))
            self._status_len = len(line)
        else:
            out.write(line + "\n")
        out.flush()

    # ------------------------------------------------------------------ shutdown and output
    def _shutdown(self) -> None:
        self._stop.set()
        if self.robot is not None:
            try:
                self.robot.speed_stop(self.cfg.safety.stop_decel_mps2)
            except (DeviceError, ValueError):
                pass
        if self.recorder is not None:
            try:
                if self.loop is not None:
                    self.loop.event(time.monotonic(), f"stop: {self.exit_reason or 'requested'}")
            finally:
                self.recorder.close()
        for role, r in (("wrist", self.wrist), ("probe", self.probe)):
            if r is not None:
                self._rate_at_stop[role] = r.rate_hz()
                r.stop()
        if self.robot is not None:
            self.robot.close()
        if self.status_tty and self._status_len:
            self.stream.write("\n")
            self._status_len = 0
        with self._rearm_done:  # release a waiting rearm()
            self._rearm_result = False
            self._rearm_gen += 1
            self._rearm_done.notify_all()
        if self._rb_phase is not None or self._rebias_req.is_set():
            self._rb_phase = None
            self._rebias_answer(False, "the run ended before the rebias finished")
        else:
            with self._rebias_done:  # release a rebias() that raced the end
                self._rebias_result = False
                self._rebias_gen += 1
                self._rebias_done.notify_all()

    def _write_summary(self, wall: float) -> None:
        from powersteer.analysis.metrics import summarize
        from powersteer.record import read_log
        from powersteer.sim import _json_default, _plots

        cfg, loop, ctl = self.cfg, self.loop, self.controller
        summary: dict[str, Any] = {
            "scenario": self.label,
            "world": "hardware",
            "robot": self.host,
            "wrist": self.wrist_spec,
            "probe": self.probe_spec,
            "dry_run": self.dry_run,
            "exit_code": self.exit_code,
            "exit_reason": self.exit_reason,
            "run_seconds": (round(self.t_end - self.t_armed, 6)
                            if self.t_armed is not None and self.t_end is not None else None),
            "wall_seconds": round(wall, 3),
            "control_rate_hz": cfg.control.rate_hz,
            "filter": cfg.filter.kind,
            "law": cfg.law.kind,
            "rebias": ({"wrist_offset": ctl.wrist_offset.round(6).tolist(),
                        "probe_offset": ctl.probe_offset.round(6).tolist()} if ctl is not None else None),
            "loop": ({"cycles": loop.stats.cycles, "wrist_samples": loop.stats.wrist_samples,
                      "probe_samples": loop.stats.probe_samples, "stops_sent": loop.stats.stops_sent,
                      "faults": dict(loop.stats.faults), **self.timing.summary()} if loop is not None else None),
            "sensors": {role: _reader_stats(r, *self._reader_rate(role))
                        for role, r in (("wrist", self.wrist), ("probe", self.probe)) if r is not None},
            "messages": list(self.messages),
            "out_dir": str(self.out),
        }
        summary["metrics"] = None
        if self.t_armed is not None and self.t_end is not None:
            log = read_log(self.out / "log.mcap")
            windowed = {name: tab.window(self.t_armed, self.t_end + 1e-9) for name, tab in log.items()}
            summary["metrics"] = summarize(windowed, self.label, config=cfg)
            if self.plots:
                try:
                    summary["plots"] = _plots(windowed, self.out, cfg)
                except Exception as exc:  # noqa: BLE001 - plots are a convenience
                    summary["plots"] = f"unavailable: {type(exc).__name__}: {exc}"
        self.summary = summary
        (self.out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")

    def _reader_rate(self, role: str) -> tuple[float | None, str]:
        """The sensor's rate for the summary and what it was measured over: the samples of the armed window over
        its duration, or (never armed) the reader's rate over its last ``devices.reader_rate_window_s`` before it
        was stopped."""
        if self.t_armed is not None and self.t_end is not None and self.t_end > self.t_armed \
                and role in self._samples_armed and role in self._samples_end:
            n = self._samples_end[role] - self._samples_armed[role]
            return n / (self.t_end - self.t_armed), "armed window"
        rate = self._rate_at_stop.get(role)
        return rate, f"the last {self.cfg.devices.reader_rate_window_s:g} s before the stop"


def _reader_stats(r: Any, rate_hz: float | None, rate_over: str) -> dict[str, Any]:
    s = r.stats
    return {"address": r.address, "samples": s.samples, "frames_bad": s.frames_bad, "reconnects": s.reconnects,
            "errors": s.errors, "rate_hz": None if rate_hz is None else round(rate_hz, 3), "rate_over": rate_over,
            "last_error": r.last_error}


def _dashboard_modes(host: str, cfg: Config) -> tuple[str, str] | None:
    """(robot mode, safety mode) from the UR dashboard server, or None when it cannot be asked."""
    import socket

    from powersteer.protocols import dashboard as db

    timeout = cfg.devices.ur_connect_timeout_s
    try:
        with socket.create_connection((host, cfg.devices.ur_dashboard_port), timeout=timeout) as sock:
            f = sock.makefile("rb")
            f.readline()  # banner
            sock.sendall(db.encode_line("robotmode"))
            robot = db.parse_robotmode(f.readline().decode("utf-8", "replace").strip())
            sock.sendall(db.encode_line("safetymode"))
            safety = db.parse_safetymode(f.readline().decode("utf-8", "replace").strip())
            return robot, safety
    except (OSError, ValueError):
        return None


def _sentence(text: str) -> str:
    """``text`` ending in a full stop (unless it ends with one, a question or an exclamation mark already)."""
    t = text.rstrip()
    return t if t.endswith((".", "?", "!")) else t + "."


def _ms(x: float) -> str:
    return f"{x * 1e3:.2f}" if math.isfinite(x) else "-"


def _fmt_vec(v: Any) -> str:
    return "(" + ", ".join(f"{float(x):.3f}" for x in v) + ")"
