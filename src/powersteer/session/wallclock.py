"""A session on devices, on the wall clock: the runner under ``powersteer run`` (:class:`~powersteer.hardware.
RunSession` is its hardware driver).

:class:`WallClockRun` owns what every wall-clock world shares: the loop's thread and its deadlines, the
operator's requests from other threads (:meth:`~WallClockRun.request_stop`, :meth:`~WallClockRun.rearm`,
:meth:`~WallClockRun.rebias`), the messages and the status line, the shutdown and ``summary.json``. A driver
supplies the start-up (:meth:`~WallClockRun._startup`: device checks, the home move, then
:meth:`~WallClockRun._rebias_and_arm`) and the devices' part of the shutdown and summary.

Each cycle (:meth:`~WallClockRun._tick`) sleeps to its deadline on ``time.monotonic`` (a late cycle is an
overrun and the schedule skips ahead rather than bursting); with ``run.phase_lock`` the deadlines are nudged so
a wrist sample arrives ``run.phase_lead_s`` before a cycle (the rate stays fixed; it only shortens how long a
sample waits to be used). Timing figures kept per run (in the summary's ``loop`` section): the cycle period
(mean, std, p99, max), overruns, and the latency from a wrist sample's arrival (its reader's monotonic stamp) to
the velocity command leaving the process (just after ``speedL`` returns), split into the wait for the cycle and
the cycle's own work. The loop's thread runs at ``run.realtime_priority`` (SCHED_FIFO) where permitted
(:mod:`powersteer.session.realtime`; the summary's ``realtime`` section says what was in force).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from array import array
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from powersteer.config import Config
from powersteer.core.types import Command, Reason
from powersteer.devices.errors import DeviceError
from powersteer.devices.ur import RobotConnectionLost
from powersteer.loop import CollectorFreeze
from powersteer.session import summary as summ
from powersteer.session.channels import SideChannel, SideChannelError
from powersteer.session.messages import Names, fmt_faults
from powersteer.session.realtime import RealtimeState, apply_realtime
from powersteer.session.rebias import rebias_timeout_s
from powersteer.session.session import Requests, Session
from powersteer.session.status import Terminal, status_line

__all__ = ["WallClockRun", "RunError", "percentiles", "OPERATOR_KEYS", "parse_operator_line", "EXIT_OK",
           "EXIT_STARTUP", "EXIT_USAGE", "EXIT_FAULT", "EXIT_INTERRUPTED"]

EXIT_OK = 0           # ran and stopped on request (or after --seconds)
EXIT_STARTUP = 1      # a start-up check refused (device missing, robot not ready, not confirmed, rebias refused)
EXIT_USAGE = 2        # a bad command line or configuration
EXIT_FAULT = 3        # the run ended on a fatal robot fault (protective stop, lost connection)
EXIT_INTERRUPTED = 130  # interrupted during start-up

#: what the operator may type on the terminal while the loop runs
OPERATOR_KEYS = ("Enter = re-arm after a fault or a stop; r + Enter = rebias both sensors here (hands off the tool, "
                 "robot still); s + Enter = stop motion (the run goes on); Ctrl-C = stop and end the run")


def parse_operator_line(line: str) -> str:
    """One line typed on the terminal -> ``"rearm"`` (an empty line: Enter), ``"rebias"`` (``r`` or ``rebias``),
    ``"stop"`` (``s`` or ``stop``; any case, surrounding blanks ignored) or ``"help"`` (anything else)."""
    s = line.strip().lower()
    if not s:
        return "rearm"
    if s in ("r", "rebias"):
        return "rebias"
    if s in ("s", "stop"):
        return "stop"
    return "help"


class RunError(RuntimeError):
    """A run could not start or had to end; ``str(exc)`` is the operator's message, ``code`` the exit code."""

    def __init__(self, message: str, code: int = EXIT_STARTUP) -> None:
        super().__init__(message)
        self.code = code


def percentiles(x: Any, qs: tuple[float, ...] = (50.0, 90.0, 99.0)) -> dict[str, float | None]:
    """``{"p50": ..., ...}`` of ``x`` (None when empty)."""
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    return {f"p{q:g}": (float(np.percentile(a, q)) if a.size else None) for q in qs}


class Timing:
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


class WallClockRun:
    """One session on the wall clock; see the module docstring. Subclasses implement :meth:`_startup` (ending in
    :meth:`_rebias_and_arm`) and may extend :meth:`_close_devices`, :meth:`_summary_devices`,
    :meth:`_sample_counts`.

    ``on_armed`` is called (in the loop thread) right after arming. ``operator_input``: the operator types re-arm
    and rebias requests (the messages say the keys). Messages and the status line go to ``stream``.
    """

    world_name = "hardware"

    def __init__(self, cfg: Config, *, host: str, out_dir: str | Path | None = None, dry_run: bool = False,
                 seconds: float | None = None, on_armed: Callable[[], None] | None = None,
                 operator_input: bool = False, stream: TextIO | None = None, status_tty: bool | None = None,
                 plots: bool = True, label: str = "run", side_channels: Sequence[SideChannel] = ()) -> None:
        if seconds is not None and not (math.isfinite(seconds) and seconds > 0):
            raise ValueError(f"--seconds must be a positive number of seconds, got {seconds!r}")
        self.cfg = cfg
        self.host = host
        self.out = Path(out_dir) if out_dir is not None else Path("runs") / (
            f"{datetime.now().strftime('%Y%m%d-%H%M%S')}-{label}")
        self.dry_run = bool(dry_run)
        self.seconds = seconds
        self.on_armed = on_armed
        self.operator_input = operator_input
        self.stream = stream if stream is not None else sys.stderr
        self.status_tty = self.stream.isatty() if status_tty is None else bool(status_tty)
        self.terminal = Terminal(self.stream, self.status_tty)
        self.plots = plots
        self.label = label
        #: observers of the run (a live view, a ROS 2 bridge), started with the session, closed at the end
        self.side_channels: list[SideChannel] = list(side_channels)
        self._channels_started: list[SideChannel] = []
        self.messages: list[str] = []
        self.summary: dict[str, Any] | None = None
        self.exit_code: int | None = None
        self.exit_reason = ""
        self.armed = threading.Event()
        self.timing = Timing()
        self.requests = Requests()
        self.session: Session | None = None
        #: commands the log holds beyond the loop's cycles: the zero command of the final speedStop (0 or 1)
        self.stop_commands = 0
        self.world: Any = None
        self.controller: Any = None
        self.loop: Any = None
        self.recorder: Any = None
        self.robot: Any = None
        self.probe: Any = None   # the probe sensor's reader (None: no probe; the driver's)
        self.confirm: Callable[[str], bool] | None = None   # asks the operator (the driver's)
        self.t_armed: float | None = None
        self.t_end: float | None = None
        #: the real-time scheduling in force during the run (run.realtime_priority; set by :meth:`run`)
        self.realtime: RealtimeState = RealtimeState()
        #: each reader's sample count when the run armed and when the loop ended (the armed window's rate)
        self._samples_armed: dict[str, int] = {}
        self._samples_end: dict[str, int] = {}
        self._collector = CollectorFreeze()
        self._stop = threading.Event()
        self._next_deadline = 0.0
        self._status_next = 0.0

    # ------------------------------------------------------------------ control from other threads
    @property
    def rebias_message(self) -> str | None:
        """The operator's message of the last in-run rebias (its result or why it was refused)."""
        return self.requests.rebias_message

    def request_stop(self) -> None:
        """Stop the run (thread- and signal-safe): speedStop, close the log, disconnect."""
        self._stop.set()

    def rearm(self, timeout_s: float = 2.0) -> bool:
        """Ask the loop to re-arm after a fault; True if it did (False: a fault is still present, or no loop)."""
        return self.requests.ask("rearm", timeout_s)

    def rebias(self, timeout_s: float | None = None) -> bool:
        """Ask the running loop to rebias both sensors at the current pose; True if new offsets were applied.

        Thread-safe, like :meth:`rearm`. The loop's thread does the work inside its cycles, the command zero
        throughout (:class:`~powersteer.session.rebias.InRunRebias`): if the controller is armed it is disarmed
        first (motion stops under the safety block's slew limit); then, once the robot is still and the inputs are
        healthy (waited for up to ``run.rebias_settle_timeout_s``), and the tool is at the home orientation or a
        gravity calibration is loaded (:func:`~powersteer.session.rebias.rebias_refusal`), the controller averages
        ``bias.samples`` readings of each sensor with its stillness check, each wrist reading minus the gravity
        model's wrench at its pose (the start-up's rebias). A refusal (moving, a fault, tilted without a gravity
        calibration, a hand on the tool) keeps the old offsets, and so does an average that a fault interrupts or
        that does not finish within the averaging's time-out (it is cancelled); :attr:`rebias_message` and the
        operator's messages say why and what to do.

        The Robotiq's own zero command is not sent in-run: it zeroes the raw reading at the current orientation,
        weight included, which the gravity model (zeroed at home) does not expect; the software average through
        the model is enough. After a success a latched sensor jump is cleared, but motion stays off until
        :meth:`rearm`, as after any fault. ``timeout_s`` (default: the settle time, the averaging's time-out and
        one more settle time) bounds the wait; the loop answers by its own deadlines. False at once when no loop
        is running (before arming, after the end).
        """
        if timeout_s is None:
            timeout_s = 2.0 * self.cfg.run.rebias_settle_timeout_s + self._rebias_timeout_s()

        def refuse() -> str | None:
            if self.t_armed is None or self._stop.is_set():
                return "no running loop to rebias (the run has not armed yet, or it has ended)"
            return None

        return self.requests.ask("rebias", timeout_s, refuse)

    def _rebias_timeout_s(self) -> float:
        return rebias_timeout_s(self.cfg, self.probe is not None)

    # ------------------------------------------------------------------ output
    def say(self, text: str) -> None:
        """A message for the operator (its own line, above the status line)."""
        self.messages.append(text)
        self.terminal.message(text)

    # ------------------------------------------------------------------ the run
    def run(self) -> int:
        """Start up, run, shut down. Returns the exit code; never raises for device or operator problems."""
        wall0 = time.monotonic()
        rc = self.cfg.run
        # the side channels' session-free set-up first (a ROS 2 node), before any device: it can hold the
        # interpreter past a connected robot's 0.1 s watchdog; a channel sets its middleware's own threads'
        # priority itself (ros.dds_priority). Their Python threads start with the session, from the loop's thread,
        # and inherit its priority. Then the loop's thread at real-time priority before the devices' threads start
        # (they inherit it)
        try:
            self._prepare_channels()
        except RunError as exc:
            self.exit_code, self.exit_reason = exc.code, str(exc)
            self.say(str(exc))
            self._close_channels()
            return self.exit_code
        self.realtime = apply_realtime(rc.realtime_priority, rc.cpu_affinity, rc.lock_memory)
        if self.realtime.message:
            self.say(self.realtime.message)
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
            self.realtime.restore()
        if self.exit_code is None:
            self.exit_code = EXIT_OK
        if self.recorder is not None:
            try:
                self._write_summary(time.monotonic() - wall0)
            except Exception as exc:  # noqa: BLE001 - the run is over; say why the summary is missing
                self.say(f"could not write the summary: {type(exc).__name__}: {exc}")
        return self.exit_code

    def _startup(self) -> None:  # pragma: no cover - the driver's
        raise NotImplementedError

    def _prepare_channels(self) -> None:
        """Each side channel's session-free set-up (its optional ``prepare()``), before any device is opened: the
        robot's watchdog is not running yet (see :mod:`powersteer.session.channels`)."""
        for ch in self.side_channels:
            prepare = getattr(ch, "prepare", None)
            if prepare is None:
                continue
            try:
                prepare()
            except SideChannelError as exc:
                raise RunError(str(exc), EXIT_STARTUP) from None
            self._channels_started.append(ch)   # closed at the end, started or not

    def _close_channels(self) -> None:
        for ch in self._channels_started:
            ch.close()
        self._channels_started.clear()

    def _check_stop(self) -> None:
        if self._stop.is_set():
            raise RunError("stopped during start-up; nothing was armed", EXIT_INTERRUPTED)

    def _make_session(self, world: Any, names: Names, errors: Callable[[], tuple[str | None, str | None]],
                      probe_present: bool) -> Session:
        """The :class:`Session` on ``world`` (its clock ``time.monotonic``), with this run's messages and requests."""
        self.world = world
        self.session = Session(self.cfg, self.controller, world, self.recorder, probe_present=probe_present,
                               operator_input=self.operator_input, say=self.say, names=names, errors=errors,
                               requests=self.requests, clock=time.monotonic)
        self.loop = self.session.loop
        for ch in self.side_channels:
            try:
                ch.start(self.session)
            except SideChannelError as exc:
                raise RunError(str(exc), EXIT_STARTUP) from None
            if ch not in self._channels_started:
                self._channels_started.append(ch)
        return self.session

    def _ask(self, question: str) -> bool:
        """Ask ``confirm`` in a thread while feeding the robot's watchdog."""
        answer: list[bool] = []

        def ask() -> None:
            try:
                answer.append(bool(self.confirm(question)))  # type: ignore[misc]
            except (EOFError, OSError, KeyboardInterrupt):
                answer.append(False)

        threading.Thread(target=ask, name="confirm", daemon=True).start()
        self._keepalive_until(lambda: bool(answer))
        return answer[0]

    def _keepalive_until(self, done: Callable[[], bool], timeout_s: float = math.inf) -> None:
        """Read the robot state (which kicks its watchdog) every half watchdog period until ``done()`` (the
        start-up's waits for the operator and for the Robotiq's zero, before the loop runs)."""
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

    def _rebias_and_arm(self, prepare: Callable[[], None] | None = None) -> None:
        """The start-up's last steps, through the running loop (which sends zero speedL and so feeds the robot's
        watchdog): the rebias (``prepare()`` first: the Robotiq's own zero), then arm."""
        s = self.session
        self.say("rebias: hands off the tool, robot still")
        self._next_deadline = time.monotonic()

        def tick() -> None:
            self._check_stop()
            self._tick(rebias=True)

        def zero_then_start() -> None:
            if prepare is not None:
                prepare()
            self._next_deadline = time.monotonic()

        rb = s.rebias_at_start(tick, zero_then_start)
        if rb is None:
            raise RunError(f"rebias did not finish within {s.rebias_timeout_s():.1f} s: the sensors stopped sending? "
                           f"(wrist: {s.errors()[0] or 'no error'})")
        if not rb.applied:
            raise RunError(f"rebias refused ({rb.message}): keep hands off the tool and the robot still, then "
                           "run again")
        self.say(f"rebias: {rb.message}")
        if not s.arm_when_hands_off(lambda: (self._check_stop(), self._tick(rebias=True))):
            if s.hands_on_refusal(time.monotonic()) is not None:
                raise RunError(f"refusing to arm after {self.cfg.safety.arm_wait_s:g} s (safety.arm_wait_s): "
                               f"{s.arm_refusal}, keep hands off while the run arms, then run again")
            raise RunError("the controller refused to arm (a fault is latched: "
                           f"{fmt_faults(s.active)}); check the devices and run again")
        self.t_armed = s.t_armed
        self._samples_armed = self._sample_counts()
        self.armed.set()
        self.say("armed: hand guiding on. " + (f"Keys: {OPERATOR_KEYS}" if self.operator_input else "Ctrl-C stops"))
        if self.on_armed is not None:
            self.on_armed()

    # ------------------------------------------------------------------ the loop
    def _main_loop(self) -> None:
        t_end = math.inf if self.seconds is None else self.t_armed + self.seconds
        self._start_input()
        try:
            while not self._stop.is_set():
                if time.monotonic() >= t_end:
                    break
                self._tick()
        finally:  # also when a fatal fault ends the loop: the armed window is in the summary
            self.t_end = time.monotonic()
            self._samples_end = self._sample_counts()

    # ------------------------------------------------------------------ operator input (stdin)
    def _start_input(self) -> None:
        if self.operator_input:
            threading.Thread(target=self._stdin_reader, name="operator-input", daemon=True).start()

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
            self.requests.rearm.set()
        elif action == "rebias":
            self.requests.rebias.set()
        elif action == "stop":
            self.requests.stop_now()
        else:
            self.requests.notes.append(f"unknown input {line.strip()[:40]!r}. Keys: {OPERATOR_KEYS}")

    def _sample_counts(self) -> dict[str, int]:
        return {}

    def _tick(self, rebias: bool = False) -> None:
        """Sleep to the next deadline, run one session cycle (faults, re-arm and rebias requests), the status."""
        cfg, s, loop, world, tm = self.cfg, self.session, self.loop, self.world, self.timing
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
        st = loop.state
        if st is not None and not st.running:
            raise RunError(f"ur: the robot at {self.host} stopped ({st.status}); the run ends. Clear the stop on "
                           "the teach pendant and run again", EXIT_FAULT)
        s.supervise(t, cmd)
        if t >= self._status_next:
            m, sd = tm.window()
            state = ("rebias" if rebias or s.rebias.busy else ("armed" if self.controller.armed else "STOPPED"))
            self.terminal.status(status_line(cmd, st, state=state, period_mean_s=m, period_std_s=sd,
                                             overruns=tm.overruns, faults=s.active, dry_run=self.dry_run))
            self._status_next = t + (cfg.run.status_interval_s if self.status_tty else 1.0)
        # schedule
        self._next_deadline += period
        now = time.monotonic()
        if now > self._next_deadline:
            tm.overruns += 1
            self._next_deadline += math.ceil((now - self._next_deadline) / period) * period

    # ------------------------------------------------------------------ shutdown and output
    def _shutdown(self) -> None:
        self._stop.set()
        stopped = False
        if self.robot is not None:
            try:
                self.robot.speed_stop(self.cfg.safety.stop_decel_mps2)
                stopped = True
            except (DeviceError, ValueError):
                pass
        if self.recorder is not None:
            try:
                if self.loop is not None:
                    t = time.monotonic()
                    if stopped:  # the speedStop that went out is the run's last command: zero, as on the twin
                        lp = self.loop
                        self.recorder.command(t, Command([0.0] * 6, (Reason.NOT_ARMED,)),
                                              lp.wrist.seq if lp.wrist is not None else None,
                                              lp.probe.seq if lp.probe is not None else None)
                        self.stop_commands = 1
                    self.loop.event(t, f"stop: {self.exit_reason or 'requested'}"
                                    + ("; speed_stop sent" if stopped else ""))
            finally:
                self.recorder.close()
        self._close_devices()
        self._close_channels()
        self.terminal.end()
        if self.session is not None:
            self.session.release_requests()
        else:
            self.requests.answer("rearm", False)
            self.requests.answer("rebias", False)

    def _close_devices(self) -> None:
        """Stop the readers and disconnect the robot (the driver's)."""

    def _summary_devices(self) -> dict[str, Any]:
        """The summary's device fields (the driver's)."""
        return {}

    def _write_summary(self, wall: float) -> None:
        cfg, loop, ctl = self.cfg, self.loop, self.controller
        devices = self._summary_devices()
        sensors = devices.pop("sensors", None)
        summary: dict[str, Any] = {
            "scenario": self.label,
            "world": self.world_name,
            **devices,
            "dry_run": self.dry_run,
            "exit_code": self.exit_code,
            "exit_reason": self.exit_reason,
            "run_seconds": (round(self.t_end - self.t_armed, 6)
                            if self.t_armed is not None and self.t_end is not None else None),
            "wall_seconds": round(wall, 3),
            **summ.common(cfg, ctl),
            "loop": ({**summ.loop_counts(loop), "faults": dict(loop.stats.faults), **self.timing.summary()}
                     if loop is not None else None),
            "realtime": self.realtime.summary(),
            "sensors": sensors or {},
            "messages": list(self.messages),
            "out_dir": str(self.out),
        }
        summary["metrics"] = None
        if self.t_armed is not None and self.t_end is not None:
            windowed = summ.window_tables(self.out, self.t_armed, self.t_end + 1e-9)
            summary.update(summ.window_metrics(windowed, self.label, cfg))
            if self.plots:
                try:
                    summary["plots"] = summ.plots(windowed, self.out, cfg)
                except Exception as exc:  # noqa: BLE001 - plots are a convenience
                    summary["plots"] = f"unavailable: {type(exc).__name__}: {exc}"
        self.summary = summary
        summ.write(self.out, summary)
