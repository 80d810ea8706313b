"""Real-time scheduling of a wall-clock loop's thread: SCHED_FIFO, CPU affinity and memory locking (issue 19).

:func:`apply_realtime` is called by the loop's own thread before it starts the devices' threads (the sensor
readers, ur_rtde's), which inherit its policy (a new thread inherits its creator's scheduling on Linux). It never
raises for a missing permission: it returns a :class:`RealtimeState` whose ``message`` names the problem and the
fix (an rtprio limit, a realtime group), and the run goes on at normal priority. :meth:`RealtimeState.restore` puts
the thread back as it was (the run is over). The state's :meth:`~RealtimeState.summary` goes into the run's
``summary.json`` (what was in force).

The parameters are ``run.realtime_priority``, ``run.cpu_affinity`` and ``run.lock_memory``
(:class:`powersteer.devices.params.RunParams`).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

__all__ = ["RealtimeState", "apply_realtime", "process_realtime", "thread_priority", "normal_priority",
           "middleware_priority", "PERMISSION_FIX"]

#: the operator's fix when SCHED_FIFO is refused (EPERM)
PERMISSION_FIX = (
    "allow real-time scheduling for this user: an rtprio limit in /etc/security/limits.d/ (e.g. a line "
    "'@realtime - rtprio 99' and the user in the 'realtime' group, then log in again), or run with "
    "CAP_SYS_NICE; or set run.realtime_priority = 0 to run at normal priority without this message")

_MCL_CURRENT, _MCL_FUTURE = 1, 2


@dataclass
class RealtimeState:
    """What :func:`apply_realtime` put in force, and what to restore."""

    requested_priority: int = 0
    policy: str = "SCHED_OTHER"
    priority: int = 0
    affinity: list[int] | None = None      # the CPUs the thread may run on (None: not read)
    memory_locked: bool = False
    messages: list[str] = field(default_factory=list)
    _old_policy: int | None = None
    _old_param: Any = None
    _old_affinity: set[int] | None = None

    @property
    def fifo(self) -> bool:
        """SCHED_FIFO is in force on the loop's thread."""
        return self.policy == "SCHED_FIFO"

    @property
    def message(self) -> str | None:
        """The operator's message (what was refused and the fix), or None when everything asked for is in force."""
        return "; ".join(self.messages) if self.messages else None

    def summary(self) -> dict[str, Any]:
        return {"requested_priority": self.requested_priority, "policy": self.policy, "priority": self.priority,
                "affinity": self.affinity, "memory_locked": self.memory_locked, "message": self.message}

    def restore(self) -> None:
        """The thread's scheduling and affinity as before :func:`apply_realtime` (memory stays locked: the
        process's pages, harmless)."""
        if not hasattr(os, "sched_setscheduler"):
            return
        try:
            if self._old_policy is not None:
                os.sched_setscheduler(0, self._old_policy, self._old_param)
            if self._old_affinity is not None:
                os.sched_setaffinity(0, self._old_affinity)
        except OSError:
            pass


def _mlockall() -> int:
    """mlockall(MCL_CURRENT | MCL_FUTURE); 0 or the errno."""
    name = ctypes.util.find_library("c")
    libc = ctypes.CDLL(name, use_errno=True)
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
        return 0
    return ctypes.get_errno() or errno.EPERM


def apply_realtime(priority: int, affinity: tuple[int, ...] = (), lock_memory: bool = False) -> RealtimeState:
    """SCHED_FIFO at ``priority`` (0: leave the scheduling alone), pin to ``affinity`` (empty: any CPU), lock the
    process's memory; for the calling thread (Linux: ``sched_setscheduler(0, ...)`` acts on the calling thread).
    Refusals become :attr:`RealtimeState.messages`; never raises for them."""
    st = RealtimeState(requested_priority=int(priority))
    if not hasattr(os, "sched_setscheduler"):
        if priority or affinity or lock_memory:
            st.messages.append(f"real-time scheduling is not available on {sys.platform}; the run goes on at "
                               "normal priority")
        return st
    st._old_policy = os.sched_getscheduler(0)
    st._old_param = os.sched_getparam(0)
    if st._old_policy == os.SCHED_FIFO:
        st.policy, st.priority = "SCHED_FIFO", st._old_param.sched_priority
    if affinity:
        cpus = set(int(c) for c in affinity)
        have = os.sched_getaffinity(0)
        try:
            os.sched_setaffinity(0, cpus)
            st._old_affinity = have
        except OSError as exc:
            n = os.cpu_count() or 0
            st.messages.append(f"run.cpu_affinity = {sorted(cpus)} refused ({exc.strerror}); this machine has CPUs "
                               f"0-{n - 1} and the process may use {sorted(have)}: set run.cpu_affinity to some of "
                               "those (or [] for any)")
    if priority > 0:
        hi = os.sched_get_priority_max(os.SCHED_FIFO)
        prio = min(int(priority), hi)
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            st.policy, st.priority = "SCHED_FIFO", prio
        except PermissionError:
            st.messages.append(f"real-time priority not permitted: SCHED_FIFO {prio} (run.realtime_priority) was "
                               f"refused, the loop runs at normal priority and its timing suffers under CPU load. "
                               f"To fix: {PERMISSION_FIX}")
        except OSError as exc:
            st.messages.append(f"SCHED_FIFO {prio} (run.realtime_priority) failed ({exc.strerror}); the loop runs "
                               "at normal priority")
    if lock_memory:
        err = _mlockall()
        if err == 0:
            st.memory_locked = True
        else:
            st.messages.append(f"run.lock_memory: mlockall failed ({os.strerror(err)}); memory is not locked. To "
                               "fix: raise the memlock limit (a 'memlock unlimited' line in "
                               "/etc/security/limits.d/ for the user) or set run.lock_memory = false")
    try:
        st.affinity = sorted(os.sched_getaffinity(0))
    except OSError:
        st.affinity = None
    return st


@contextmanager
def thread_priority(priority: int) -> Iterator[tuple[int, int] | None]:
    """The calling thread at SCHED_FIFO ``priority`` (0: normal scheduling, SCHED_OTHER) inside the block, as it
    was after: for the set-up of a middleware whose own threads (DDS discovery and transport) inherit the creating
    thread's policy, whatever policy the process was started with (a child of a real-time process inherits
    SCHED_FIFO). Yields the (policy, priority) in force inside, or None where nothing could be changed; a refused
    SCHED_FIFO leaves normal scheduling; never raises."""
    if not hasattr(os, "sched_setscheduler"):
        yield None
        return
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    except OSError:
        yield None
        return
    want = (os.SCHED_FIFO, int(priority)) if priority > 0 else (os.SCHED_OTHER, 0)
    got: tuple[int, int] | None = None
    if (policy, param.sched_priority) == want:
        got = want
    else:
        for pol, prio in (want, (os.SCHED_OTHER, 0)):
            try:
                os.sched_setscheduler(0, pol, os.sched_param(prio))
                got = (pol, prio)
                break
            except OSError:
                continue
    try:
        yield got
    finally:
        if got is not None and (policy, param.sched_priority) != got:
            try:
                os.sched_setscheduler(0, policy, param)
            except OSError:
                pass


def normal_priority() -> Any:
    """:func:`thread_priority` (0): the calling thread at normal scheduling inside the block."""
    return thread_priority(0)


def middleware_priority(run_priority: int, priority: int) -> int:
    """The SCHED_FIFO priority for a middleware's own threads beside a loop at ``run_priority`` (0: the loop at
    normal scheduling): ``priority`` capped at ``run_priority - 1``; 0 (normal scheduling) when either is 0."""
    if run_priority <= 0 or priority <= 0:
        return 0
    return max(0, min(int(priority), int(run_priority) - 1))


def process_realtime(pid: int, priority: int) -> int:
    """SCHED_FIFO at ``priority`` for every thread of process ``pid`` (Linux ``/proc/<pid>/task``): the emulated
    bench's robot controller in its child process stands in for the controller's own real-time machine, which a
    load on this PC does not slow. Returns the number of threads set; raises ``PermissionError`` where not
    permitted (the message names :data:`PERMISSION_FIX`)."""
    n = 0
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{int(pid)}/task")]
    except OSError:
        tids = [int(pid)]
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
            n += 1
        except ProcessLookupError:
            continue
        except PermissionError:
            raise PermissionError(f"SCHED_FIFO {priority} for process {pid} not permitted. To fix: "
                                  f"{PERMISSION_FIX}") from None
    return n
