"""An emulator in a ``spawn`` child process, driven over a pipe: both sides of the protocol.

Why a child process at all: ur_rtde's constructors hold the GIL while they connect, so a ur_rtde client and
an emulator cannot share a Python process (see :mod:`powersteer.emulators.ur_process`).

The pipe carries ``(name, args)`` requests from the parent and ``(kind, value)`` answers from the child:
``("ready", value)`` once the emulator is up (or ``("err", message)`` if it could not start), then one
``("ok", result)`` or ``("err", message)`` per request, and ``("stopped", None)`` after ``"__stop__"``.

* Child side: :func:`serve` answers requests until the parent stops it or goes away.
* Parent side: :class:`ChildEmulator` starts the child, waits for ``ready``, forwards :meth:`~ChildEmulator.call`
  and stops it (:func:`stop_child`).
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from collections.abc import Callable
from typing import Any, Self

__all__ = ["ChildEmulator", "report_start_failure", "serve", "stop_child"]

#: the request that ends the child's loop
STOP = "__stop__"


# --------------------------------------------------------------------------------------------
# Child side
# --------------------------------------------------------------------------------------------
def report_start_failure(conn: Any, exc: BaseException) -> None:
    """Tell the parent the emulator could not be built or started (instead of ``ready``)."""
    conn.send(("err", f"{type(exc).__name__}: {exc}"))


def serve(conn: Any, ready: Any, names: tuple[str, ...], noun: str, run: Callable[[str, tuple], Any],
          hub: Any, close: Callable[[], None]) -> None:
    """Send ``("ready", ready)``, then answer each ``(name, args)`` with ``run(name, args)`` until ``__stop__``
    or the parent's end of the pipe closes; ``close()`` then shuts the emulator down.

    A name outside ``names`` (a remote ``noun``: "call", "method") or a dead twin-hub thread (``hub.error``)
    is answered with an error, as is an exception raised by ``run`` (with its traceback).
    """
    conn.send(("ready", ready))
    try:
        while True:
            try:
                name, args = conn.recv()
            except EOFError:
                break
            if name == STOP:
                break
            if name not in names:
                conn.send(("err", f"unknown remote {noun} {name!r}; choose one of {', '.join(names)}"))
                continue
            if hub.error is not None:
                conn.send(("err", f"the twin hub thread died: {hub.error!r}"))
                continue
            try:
                conn.send(("ok", run(name, args)))
            except Exception as exc:  # noqa: BLE001 - reported to the parent
                conn.send(("err", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))
    finally:
        close()
        try:
            conn.send(("stopped", None))
        except (OSError, BrokenPipeError):
            pass


# --------------------------------------------------------------------------------------------
# Parent side
# --------------------------------------------------------------------------------------------
def stop_child(proc: Any, conn: Any) -> None:
    """Ask an emulator child process to stop over its pipe, then join it (terminate if it hangs)."""
    if conn is not None:
        try:
            conn.send((STOP, ()))
            conn.poll(5.0)
        except (OSError, BrokenPipeError):
            pass
        conn.close()
    if proc is not None:
        proc.join(timeout=5.0)
        if proc.is_alive():
            proc.terminate()
            proc.join(timeout=2.0)


class ChildEmulator:
    """The parent's handle on an emulator child process (a context manager, or ``start()``/``stop()``).

    A subclass sets :attr:`what` (its name in messages) and implements :meth:`_child` (the child's entry
    point, its arguments after the pipe, and the process name); :meth:`_label` may add where it runs and
    :meth:`_ready` keeps what the child sent with ``ready``.
    """

    what = "emulator process"

    def __init__(self, start_timeout_s: float) -> None:
        self.start_timeout_s = start_timeout_s
        self._proc: Any = None
        self._conn: Any = None

    def _child(self) -> tuple[Callable[..., None], tuple, str]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _label(self) -> str:
        return self.what

    def _ready(self, value: Any) -> None:
        pass

    def start(self) -> Self:
        if self._proc is not None:
            return self
        target, args, name = self._child()
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        self._proc = ctx.Process(target=target, args=(child, *args), name=name, daemon=True)
        self._proc.start()
        child.close()
        self._conn = parent
        if not parent.poll(self.start_timeout_s):
            self.stop()
            raise RuntimeError(f"{self._label()} did not start within {self.start_timeout_s} s")
        try:
            kind, val = parent.recv()
        except EOFError:
            kind, val = "err", f"the child process exited (code {self._proc.exitcode})"
        if kind != "ready":
            self.stop()
            raise RuntimeError(f"{self._label()} failed to start: {val}")
        self._ready(val)
        return self

    def call(self, name: str, *args: Any, timeout_s: float = 10.0) -> Any:
        """Run ``name(*args)`` (one of the names the child serves) in the child; returns its result."""
        if self._conn is None:
            raise RuntimeError(f"{self.what} is not running; call start() first")
        self._conn.send((name, args))
        if not self._conn.poll(timeout_s):
            raise RuntimeError(f"{self._label()}: no answer to {name} within {timeout_s} s")
        try:
            kind, val = self._conn.recv()
        except EOFError:
            raise RuntimeError(f"{self._label()}: it exited while running {name}") from None
        if kind != "ok":
            raise RuntimeError(f"{self._label()}: {name} failed: {val}")
        return val

    def stop(self) -> None:
        proc, conn = self._proc, self._conn
        self._proc = self._conn = None
        stop_child(proc, conn)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
