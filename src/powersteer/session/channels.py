"""Side channels: the loop's cycles handed to consumers in other threads, never in the loop's way.

A live view, a ROS 2 bridge or any other observer of a run attaches a :class:`Tap` to the
:class:`~powersteer.session.session.Session` (``Session(..., taps=[tap])`` or :meth:`Session.attach`). Once a cycle,
after the loop's step, the session pushes one :class:`Snapshot` into every tap: a ``deque.append`` of references to
objects the loop made anyway (the command, the samples, the robot state are new objects every cycle and never
changed afterwards), so the loop pays well under a microsecond per tap and never waits. The tap is bounded
(``maxlen``) and drops its oldest snapshot when full: a slow or absent consumer loses data, the loop never slows
down. The consumer calls :meth:`Tap.drain` from its own thread (``deque`` appends and pops are atomic in CPython).

The operator's messages reach the taps too (:meth:`Tap.note`), so a view can show them as a feed.

Requests travel the other way through :class:`~powersteer.session.session.Requests`: ``stop``, ``rearm`` and
``rebias`` are the same state machine as the keyboard keys.

A :class:`SideChannel` is what a driver is handed (``run_twin(..., side_channels=[...])``,
``WallClockRun(..., side_channels=[...])``): once the run's session exists the driver calls ``start(session)`` (the
channel attaches its tap, keeps ``session.requests`` and starts its own thread or process), and ``close()`` when
the run ends, whatever the reason. A channel that cannot start raises :class:`SideChannelError` with the
operator's message; the run does not start.

A channel may also have ``prepare()``: the part of its set-up that needs no session and may hold the interpreter
for a while (importing a middleware, creating its node and endpoints). A wall-clock driver calls it before it
opens any device, so that it never runs while a connected robot's watchdog waits for the next command (a UR stops
its control script after 0.1 s without one); ``start`` does it itself when it was not called.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from powersteer.core.types import Command, ProbeSample, RobotState, WrenchSample

if TYPE_CHECKING:
    from powersteer.session.session import Session

__all__ = ["SideChannel", "SideChannelError", "Snapshot", "Tap"]


class SideChannelError(RuntimeError):
    """A side channel could not start (a port in use, a missing extra); ``str(exc)`` says why and what to do."""


class SideChannel(Protocol):
    """An observer of a run with its own thread or process: a live view, a ROS 2 bridge."""

    def start(self, session: Session) -> None:
        """Attach to the run's session (its taps, its requests) and start serving; raises SideChannelError."""

    def close(self) -> None:
        """Stop serving and release everything (called once, after the run's stop; must not raise)."""


@dataclass(slots=True, frozen=True)
class Snapshot:
    """One cycle as the loop saw it (all references, nothing copied).

    ``t``: the cycle's time on the world's clock (s); ``command``: the controller's output (its ``twist_base``,
    ``hand_wrench_base``, ``probe_force_base``, ``fixture_active`` and ``reasons``); ``state``: the newest robot
    state (None before the first); ``wrist``/``probe``: the newest samples (None before the first);
    ``armed``: the controller is armed; ``rebiasing``: a rebias average or the in-run rebias is running;
    ``latched``: a fault is latched (motion stays off until a re-arm); ``cycle``: the loop's cycle count;
    ``hold``: the contact-force hold's state of the cycle, the dict the log's ``/control/hold`` carries (its
    ``target_n``, ``phase``, ``gate``, ...; None with the seed's pose hold).
    """

    t: float
    command: Command
    state: RobotState | None
    wrist: WrenchSample | None
    probe: ProbeSample | None
    armed: bool
    rebiasing: bool
    latched: bool
    cycle: int
    hold: dict | None = None


class Tap:
    """A bounded, drop-oldest buffer of :class:`Snapshot` (and the operator's notes) for one consumer.

    ``maxlen``: snapshots kept (the default, 1000, is 2 s at 500 Hz: a consumer that drains at 30 Hz or faster
    loses nothing). :attr:`pushed` counts every snapshot offered, so ``pushed - taken`` is what was dropped.
    """

    def __init__(self, maxlen: int = 1000, notes_maxlen: int = 200) -> None:
        if maxlen < 1 or notes_maxlen < 1:
            raise ValueError(f"a tap keeps at least one snapshot and one note (got maxlen={maxlen}, "
                             f"notes_maxlen={notes_maxlen})")
        self._buf: deque[Snapshot] = deque(maxlen=maxlen)
        self._notes: deque[tuple[float, str]] = deque(maxlen=notes_maxlen)
        self.pushed = 0
        self.taken = 0

    # -- the loop's side (never blocks) --------------------------------------------------------------
    def push(self, snap: Snapshot) -> None:
        self._buf.append(snap)
        self.pushed += 1

    def note(self, t: float, text: str) -> None:
        self._notes.append((t, text))

    # -- the consumer's side ---------------------------------------------------------------------------
    def drain(self) -> list[Snapshot]:
        """Every snapshot held, oldest first (and the buffer emptied)."""
        out: list[Snapshot] = []
        pop = self._buf.popleft
        try:
            while True:
                out.append(pop())
        except IndexError:
            pass
        self.taken += len(out)
        return out

    def drain_notes(self) -> list[tuple[float, str]]:
        """Every operator message held as ``(t, text)``, oldest first."""
        out: list[tuple[float, str]] = []
        pop = self._notes.popleft
        try:
            while True:
                out.append(pop())
        except IndexError:
            pass
        return out

    @property
    def dropped(self) -> int:
        """Snapshots lost to a full buffer (or not yet drained)."""
        return self.pushed - self.taken - len(self._buf)

    def __repr__(self) -> str:
        return f"Tap(held={len(self._buf)}, pushed={self.pushed}, dropped={self.dropped})"

    def __getstate__(self) -> Any:  # a tap holds live references; it is not something to pickle
        raise TypeError("a Tap is a live buffer of one run; it cannot be pickled")
