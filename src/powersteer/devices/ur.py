"""The UR5 driver: state in and Cartesian velocity out over RTDE, through ur_rtde (PyPI ``ur-rtde`` 1.6.5).

:class:`URRobot` satisfies the robot part of :class:`powersteer.loop.World` (``robot_state``, ``speedl``,
``speed_stop``) on ``rtde_receive.RTDEReceiveInterface`` and ``rtde_control.RTDEControlInterface``.

Connecting with a deadline. ur_rtde waits without a deadline for a controller that accepts a connection and
never answers, and its Python constructors hold the GIL while they wait, so neither a worker thread nor a
timer can interrupt them (the whole process freezes). :meth:`URRobot.connect` therefore first probes the
controller with plain sockets, each step with ``devices.ur_connect_timeout_s``: the dashboard banner
(29999), the RTDE protocol and controller versions (30004), one streamed RTDE data package (proving the
controller streams), and a TCP connection to the script port (30003). Only a controller that passed the
probe is handed to ur_rtde. (A controller that dies in the fraction of a second between the probe and
ur_rtde's handshake can still hang the constructor; nothing short of a separate process avoids that.)

The watchdog. At connect the control script's RTDE watchdog is armed (``setWatchdog(devices.ur_watchdog_min_hz)``):
when no RTDE package writes the command register for ``1/min_hz`` s, the controller stops the script and
the robot. Every ``speedL`` writes that register, so it feeds the watchdog; a cycle that sends no command
kicks it from :meth:`URRobot.robot_state` (the loop reads the robot every cycle). A kick is never sent in
the same cycle after a ``speedL``: both write the command register, and the controller sees only the last
value of a cycle, so a kick after a ``speedL`` would swallow it. While no ``speedL`` is in force (from the
connection, and after a ``speedStop`` or a move, until the next ``speedL``) the robot stands still or runs a move
to a known target, and a pause of the caller (a side channel starting, a garbage collection, the calibration's
arithmetic between poses) must not stop the script: a background thread (the *idle keeper*) then kicks the
watchdog once the last command or kick is ``devices.ur_idle_keepalive_fraction`` of its period old. From the
first ``speedL`` on it never kicks, so a loop that stalls while it streams still stops the robot.

A lost connection. ur_rtde 1.6.5 heals a dropped control connection by itself, from two places: the
control interface's own receive thread calls its ``reconnect()`` when its socket fails, and so does every
command (``sendCommand``) that fails to send, in the caller's thread. Two threads then tear down and reopen the
same sockets at once, and a command sent into that (e.g. a ``speedStop`` after the receive interface saw the
controller go) can crash the process (a segmentation fault, seen on the emulated bench when its controller was
killed while a run was armed). So the first sign of a lost connection (a TCP connection closed, either
interface reporting itself disconnected, or any ur_rtde call raising) marks the robot *lost*
(:attr:`URRobot.lost`): from then on no call goes into the interfaces except their documented
``disconnect()``, which joins the control interface's receive thread before it closes anything; state reads
and commands raise :class:`RobotConnectionLost` at once. Our own calls into ur_rtde are serialised by a lock,
so two threads of this process never call it at the same time.

Each call checks the connections first, without asking ur_rtde's threads: the kernel's state of the TCP
connections ur_rtde opened to the RTDE port (:class:`RtdeLinks`, Linux: a controller that closed or reset them
reads CLOSE_WAIT or CLOSE the moment its FIN or RST arrives), then both interfaces' ``isConnected()``. So a
command is not the first to meet a dead socket, which would run ur_rtde's reconnect in our thread beside its
receive thread's; what is left is a controller that dies in the microseconds between the check and the send.

Times. ``RobotState.t`` is the ``time.monotonic()`` at which this process first saw the controller
timestamp of the state (the receive interface does not expose arrival times); while the stream stalls the
timestamp does not change, ``t`` stays old, and the loop's stale-state check fires.
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the root schema, for annotations only
    from powersteer.config import Config
from powersteer.core.types import RobotState
from powersteer.devices.errors import DeviceError
from powersteer.protocols import dashboard as db
from powersteer.protocols import rtde

__all__ = ["URRobot", "RobotConnectionLost", "RtdeLinks", "probe_controller", "dashboard_modes", "ROBOT_MODE_RUNNING",
           "SAFETY_MODE_NORMAL", "RUNTIME_PLAYING"]

ROBOT_MODE_RUNNING = 7  # protocols.md §1.4
SAFETY_MODE_NORMAL = 1
RUNTIME_PLAYING = 2
_RUNTIME_NAMES = {0: "STOPPING", 1: "STOPPED", 2: "PLAYING", 3: "PAUSING", 4: "PAUSED", 5: "RESUMING"}
#: ur_rtde's accepted ranges (protocols.md §1.8: speedL acceleration [0, 150] m/s²)
_TOOL_ACCEL_MAX = 150.0
_RTDE_RATE = {"e-series": 500.0, "cb3": 125.0}  # protocols.md §1.6
#: ur_rtde's default ur_cap_port argument (the URCap's port; unused with FLAG_UPLOAD_SCRIPT), passed only to reach
#: the rt_priority argument after it
_UR_CAP_PORT = 50002


class RobotConnectionLost(DeviceError):
    """The controller stopped answering (a lost RTDE connection); ``str(exc)`` is the operator's message."""


#: Linux TCP states (include/net/tcp_states.h)
_TCP_ESTABLISHED = 1
_TCP_STATES = {1: "ESTABLISHED", 2: "SYN_SENT", 3: "SYN_RECV", 4: "FIN_WAIT1", 5: "FIN_WAIT2", 6: "TIME_WAIT",
               7: "CLOSE", 8: "CLOSE_WAIT", 9: "LAST_ACK", 10: "LISTEN", 11: "CLOSING"}


def _socket_inodes() -> dict[int, int]:
    """This process's open sockets, file descriptor -> socket inode (Linux /proc; empty elsewhere)."""
    out: dict[int, int] = {}
    try:
        names = os.listdir("/proc/self/fd")
    except OSError:
        return out
    for n in names:
        try:
            link = os.readlink(f"/proc/self/fd/{n}")
        except OSError:
            continue
        if link.startswith("socket:[") and link.endswith("]"):
            out[int(n)] = int(link[8:-1])
    return out


class RtdeLinks:
    """The kernel's view of the TCP connections a library opened to one port, read without the library.

    :meth:`adopt` takes the TCP sockets connected to ``port`` that appeared since a :func:`_socket_inodes`
    snapshot (each as a duplicate of its descriptor, so a number reused after the library closed its socket is
    never read); :meth:`broken` gives the state of the first one that is no longer ESTABLISHED
    (``getsockopt(TCP_INFO)``: CLOSE_WAIT once the peer's FIN arrived, CLOSE after a reset), or None. Where the
    platform has no ``/proc`` or ``TCP_INFO`` nothing is adopted and :meth:`broken` is always None. :meth:`close`
    closes the duplicates (the connections close when the library has closed its own descriptors too)."""

    def __init__(self, port: int) -> None:
        self.port = int(port)
        self.socks: list[socket.socket] = []

    def adopt(self, before: dict[int, int]) -> int:
        """Take the new connections to :attr:`port`; returns how many."""
        if not hasattr(socket, "TCP_INFO"):
            return 0
        old = set(before.values())
        n = 0
        for fd, ino in _socket_inodes().items():
            if ino in old:
                continue
            try:
                s = socket.socket(fileno=os.dup(fd))
            except OSError:
                continue
            try:
                keep = s.type == socket.SOCK_STREAM and s.getpeername()[1] == self.port
            except (OSError, IndexError, TypeError):
                keep = False
            if keep:
                self.socks.append(s)
                n += 1
            else:
                s.close()
        return n

    def broken(self) -> str | None:
        for s in self.socks:
            try:
                state = s.getsockopt(socket.IPPROTO_TCP, socket.TCP_INFO, 1)[0]
            except OSError as exc:
                return f"unreadable: {exc}"
            if state != _TCP_ESTABLISHED:
                return _TCP_STATES.get(state, str(state))
        return None

    def close(self) -> None:
        for s in self.socks:
            s.close()
        self.socks.clear()


def _hint(host: str) -> str:
    return f"is the robot on and in remote control? is {host} the robot?"


def _fail(host: str, port: int, what: str) -> DeviceError:
    return DeviceError(f"ur: {what} ({host}:{port}); {_hint(host)}")


def _connect(host: str, port: int, timeout: float, what: str) -> socket.socket:
    try:
        s = socket.create_connection((host, port), timeout=timeout)
    except ConnectionRefusedError:
        raise _fail(host, port, f"nothing listens on the {what} port (connection refused)") from None
    except TimeoutError:
        raise _fail(host, port, f"no answer to a TCP connection to the {what} port within {timeout:.1f} s") from None
    except OSError as exc:
        raise _fail(host, port, f"cannot reach the {what} port: {exc}") from None
    s.settimeout(timeout)
    return s


def _recv_some(s: socket.socket, host: str, port: int, timeout: float, what: str) -> bytes:
    try:
        data = s.recv(65536)
    except TimeoutError:
        raise _fail(host, port, f"connected, but no {what} within {timeout:.1f} s") from None
    except OSError as exc:
        raise _fail(host, port, f"connection failed while waiting for {what}: {exc}") from None
    if not data:
        raise _fail(host, port, f"the controller closed the connection instead of sending {what}")
    return data


def _rtde_exchange(s: socket.socket, dec: rtde.PacketDecoder, request: bytes | None, want: int, host: str,
                   port: int, timeout: float, what: str) -> rtde.Packet:
    if request is not None:
        s.sendall(request)
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise _fail(host, port, f"connected, but no {what} within {timeout:.1f} s")
        s.settimeout(left)
        for pkt in dec.feed(_recv_some(s, host, port, timeout, what)):
            if pkt.type == want:
                return pkt


def dashboard_modes(host: str, cfg: Config) -> tuple[str, str] | None:
    """(robot mode, safety mode) from the UR dashboard server, or None when it cannot be asked."""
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


def _rtde_handshake(s: Any, dec: Any, host: str, p: int, timeout_s: float) -> tuple[int, int, int, int]:
    """RTDE protocol version 2 asked for and accepted, then the controller's URControl version, on socket ``s``."""
    T = rtde.PackageType
    pkt = _rtde_exchange(s, dec, rtde.encode_request_protocol_version(2), T.REQUEST_PROTOCOL_VERSION,
                         host, p, timeout_s, "RTDE protocol-version reply")
    if not rtde.decode_accepted(pkt.payload):
        raise _fail(host, p, "the controller refused RTDE protocol version 2 (URControl older than 3.5?)")
    pkt = _rtde_exchange(s, dec, rtde.encode_get_urcontrol_version(), T.GET_URCONTROL_VERSION,
                         host, p, timeout_s, "RTDE controller-version reply")
    return rtde.decode_urcontrol_version(pkt.payload)


def controller_generation(host: str, cfg: Config, timeout_s: float) -> tuple[str, tuple[int, int, int, int]]:
    """The generation of the UR controller at ``host`` (``"e-series"``: URControl 5 or later, ``"cb3"``: 3.x) and
    its URControl version, from the RTDE port's version request (a deadline per step). Raises
    :class:`DeviceError` naming the port when it does not answer."""
    p = cfg.devices.ur_rtde_port
    with _connect(host, p, timeout_s, "RTDE") as s:
        dec = rtde.PacketDecoder()
        version = _rtde_handshake(s, dec, host, p, timeout_s)
    return ("e-series" if version[0] >= 5 else "cb3"), version


def rtde_rate_hz(generation: str) -> float:
    """The RTDE (and control) rate of a controller generation (protocols.md §1.6)."""
    return _RTDE_RATE[generation]


def probe_controller(host: str, cfg: Config, timeout_s: float) -> tuple[int, int, int, int]:
    """Check, with plain sockets and a deadline per step, that a UR controller answers on ``host``.

    Returns the URControl version (major, minor, bugfix, build). Raises :class:`DeviceError` naming the port
    that failed and what was expected.
    """
    dc = cfg.devices
    # 1. dashboard: the banner line
    p = dc.ur_dashboard_port
    with _connect(host, p, timeout_s, "dashboard") as s:
        buf = b""
        deadline = time.monotonic() + timeout_s
        while b"\n" not in buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise _fail(host, p, f"connected, but no dashboard banner within {timeout_s:.1f} s")
            s.settimeout(left)
            buf += _recv_some(s, host, p, timeout_s, "dashboard banner")
        banner = buf.split(b"\n", 1)[0].decode("utf-8", "replace").strip()
        if not banner.startswith("Connected: Universal Robots Dashboard Server"):
            raise _fail(host, p, f"the dashboard port answered {banner!r}, not the UR dashboard banner")
        try:
            s.sendall(db.encode_line("quit"))
        except OSError:
            pass
    # 2. RTDE: protocol version, controller version, one streamed package
    p = dc.ur_rtde_port
    with _connect(host, p, timeout_s, "RTDE") as s:
        dec = rtde.PacketDecoder()
        T = rtde.PackageType
        version = _rtde_handshake(s, dec, host, p, timeout_s)
        # the generation decides the output rate asked for below (a controller refuses a rate above its maximum)
        major = version[0]
        gen = cfg.robot.generation
        if (gen == "e-series") != (major >= 5):
            actual = "e-Series" if major >= 5 else "CB3"
            raise DeviceError(
                f"ur: the controller at {host} reports URControl {'.'.join(map(str, version))} ({actual}), but "
                f"robot.generation is {gen!r}; set robot.generation = \"{'e-series' if major >= 5 else 'cb3'}\""
            )
        rate = _RTDE_RATE[gen]
        pkt = _rtde_exchange(s, dec, rtde.encode_setup_outputs(["timestamp"], rate),
                             T.CONTROL_PACKAGE_SETUP_OUTPUTS, host, p, timeout_s, "RTDE output-setup reply")
        rid, types = rtde.decode_setup_reply(pkt.payload)
        if rid == 0:
            raise _fail(host, p, f"the controller refused an RTDE output recipe 'timestamp' at {rate} Hz ({types})")
        pkt = _rtde_exchange(s, dec, rtde.encode_start(), T.CONTROL_PACKAGE_START, host, p, timeout_s,
                             "RTDE start reply")
        if not rtde.decode_accepted(pkt.payload):
            raise _fail(host, p, "the controller refused to start RTDE streaming")
        _rtde_exchange(s, dec, None, T.DATA_PACKAGE, host, p, timeout_s, "RTDE data package after start")
        try:
            s.sendall(rtde.encode_pause())
        except OSError:
            pass
    # 3. script port: it must accept a connection (ur_rtde uploads its control script there)
    p = dc.ur_realtime_port
    with _connect(host, p, timeout_s, "script (real-time)"):
        pass
    return version


def _vec6(x: Any, what: str) -> list[float]:
    try:
        v = [float(e) for e in x]
    except TypeError:
        raise ValueError(f"{what}: expected 6 numbers, got {x!r}") from None
    if len(v) != 6:
        raise ValueError(f"{what}: expected 6 numbers, got {len(v)}")
    if not all(math.isfinite(e) for e in v):
        raise ValueError(f"{what}: contains NaN/inf: {v}")
    return v


def _positive(x: float, what: str, hi: float | None = None) -> float:
    x = float(x)
    if not (math.isfinite(x) and x > 0.0 and (hi is None or x <= hi)):
        rng = f"(0, {hi}]" if hi is not None else "> 0"
        raise ValueError(f"{what} must be {rng}, got {x}")
    return x


#: the commands that start (True) or end (False) a speedL stream: the idle keeper kicks only outside one
_STREAMING_STATE = {"speedL": True, "speedStop": False, "moveL": False, "moveJ": False, "stopL": False,
                    "stopScript": False}


class URRobot:
    """A UR robot over ur_rtde; see the module docstring."""

    def __init__(self, host: str, cfg: Config, *, connect_timeout_s: float | None = None,
                 upper_range_registers: bool = False) -> None:
        if not all(hasattr(cfg, k) for k in ("robot", "devices", "safety")):  # the root schema's sections
            raise ValueError(f"URRobot needs a powersteer.config.Config, got {type(cfg).__name__}")
        if not host:
            raise ValueError("URRobot: host is empty; set robot.host to the robot's IP address")
        self.host = host
        self.cfg = cfg
        self.timeout_s = cfg.devices.ur_connect_timeout_s if connect_timeout_s is None else float(connect_timeout_s)
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError(f"connect_timeout_s must be a positive number of seconds, got {connect_timeout_s!r}")
        self.frequency_hz = _RTDE_RATE[cfg.robot.generation]
        self.upper_range_registers = bool(upper_range_registers)
        self.version: tuple[int, int, int, int] | None = None
        self._rcv: Any = None
        self._ctl: Any = None
        self._last_ts: float | None = None
        self._last_arrival = 0.0
        self._commanded = False
        self._lock = threading.RLock()
        self._links = RtdeLinks(cfg.devices.ur_rtde_port)
        #: why the connection counts as lost (None while it is up); see the module docstring
        self.lost: str | None = None
        #: a speedL is in force (the idle keeper does not kick); see the module docstring
        self._streaming = False
        self._last_sent = 0.0
        #: the idle keeper's kicks so far
        self.keepalive_kicks = 0
        #: robot_state reads that straddled a packet and were read again (devices.ur_state_read_attempts)
        self.torn_reads = 0
        self._state_attempts = int(cfg.devices.ur_state_read_attempts)
        self._keeper: threading.Thread | None = None
        self._keeper_stop = threading.Event()
        self.connect()

    # ------------------------------------------------------------------ connection
    def connect(self) -> None:
        """Probe the controller (deadline), then open ur_rtde's receive and control interfaces, arm the watchdog."""
        with self._lock:
            self._connect()
        self._start_keeper()

    def _start_keeper(self) -> None:
        frac = self.cfg.devices.ur_idle_keepalive_fraction
        if frac <= 0.0 or (self._keeper is not None and self._keeper.is_alive()):
            return
        self._keeper_stop.clear()
        self._keeper = threading.Thread(target=self._keep_idle, args=(frac / self.cfg.devices.ur_watchdog_min_hz,),
                                        name=f"ur-idle-keeper {self.host}", daemon=True)
        self._keeper.start()

    def _keep_idle(self, age_s: float) -> None:
        """The idle keeper (see the module docstring): every ``age_s``/2, while no speedL is in force, a kick when
        the last command or kick is ``age_s`` old. A failed kick is left to the caller's next call, which says why."""
        poll = 0.5 * age_s
        while not self._keeper_stop.wait(poll):
            if self._streaming or self.lost is not None or not self._lock.acquire(timeout=poll):
                continue
            try:
                if self._streaming or self.lost is not None or self._ctl is None or self._keeper_stop.is_set():
                    continue
                if time.monotonic() - self._last_sent < age_s:
                    continue
                c = self._need("control")
                if self._call("kickWatchdog", c.kickWatchdog):
                    self.keepalive_kicks += 1
                self._last_sent = time.monotonic()
            except DeviceError:
                continue
            finally:
                self._lock.release()

    def _stop_keeper(self) -> None:
        self._keeper_stop.set()
        k = self._keeper
        if k is not None and k is not threading.current_thread():
            k.join(timeout=1.0)
        self._keeper = None

    def _connect(self) -> None:
        self.lost = None
        self._streaming = False
        self.version = probe_controller(self.host, self.cfg, self.timeout_s)
        try:
            import rtde_control
            import rtde_receive
        except ImportError as exc:
            raise DeviceError(f"ur: the ur-rtde package is missing ({exc}); install ur-rtde==1.6.5") from None
        port = self.cfg.devices.ur_rtde_port
        before = _socket_inodes()
        try:
            self._rcv = rtde_receive.RTDEReceiveInterface(self.host, self.frequency_hz, [], False, False,
                                                          self._rt_priority("receive"))
        except Exception as exc:  # noqa: BLE001 - every ur_rtde failure becomes a DeviceError
            raise _fail(self.host, port, f"ur_rtde RTDEReceiveInterface failed: {exc}") from None
        self._links.adopt(before)
        before = _socket_inodes()
        flags = rtde_control.RTDEControlInterface.FLAG_UPLOAD_SCRIPT
        if self.upper_range_registers:
            flags |= rtde_control.RTDEControlInterface.FLAG_UPPER_RANGE_REGISTERS
        try:
            self._ctl = rtde_control.RTDEControlInterface(self.host, self.frequency_hz, flags,
                                                          _UR_CAP_PORT,
                                                          self._rt_priority("control"))
        except Exception as exc:  # noqa: BLE001
            self._disconnect_quietly()
            raise _fail(self.host, port, f"ur_rtde RTDEControlInterface failed: {exc}") from None
        self._links.adopt(before)
        try:
            ok = self._call("setWatchdog", self._ctl.setWatchdog, self.cfg.devices.ur_watchdog_min_hz)
        except DeviceError:
            self._disconnect_quietly()
            raise
        if not ok:
            self._disconnect_quietly()
            raise DeviceError(f"ur: the controller at {self.host} refused setWatchdog "
                              f"({self.cfg.devices.ur_watchdog_min_hz} Hz); {self._status_text()}")
        self._last_ts = None
        self._commanded = True  # the setWatchdog command just fed it
        self._last_sent = time.monotonic()

    def _rt_priority(self, which: str) -> int:
        """ur_rtde's ``rt_priority`` for its ``which`` ("receive" / "control") thread: ``run.rtde_<which>_priority``
        when the calling thread runs SCHED_FIFO (``run.realtime_priority`` in force,
        :mod:`powersteer.session.realtime`), else -1 (ur_rtde leaves its threads' scheduling alone; they inherit
        the caller's)."""
        try:
            fifo = os.sched_getscheduler(0) == os.SCHED_FIFO
        except (AttributeError, OSError):
            fifo = False
        run = getattr(self.cfg, "run", None)
        if not fifo or run is None:
            return -1
        return int(getattr(run, f"rtde_{which}_priority"))

    def reconnect(self) -> None:
        """Drop the ur_rtde interfaces and connect again (probe first)."""
        with self._lock:
            self._disconnect_quietly()
            self._connect()
        self._start_keeper()

    def close(self) -> None:
        """speedStop, stopScript, disconnect; best effort (never raises). After a lost connection only the
        interfaces' ``disconnect()`` is called (see the module docstring)."""
        self._stop_keeper()
        with self._lock:
            c = self._ctl
            if c is not None and self.lost is None:
                for fn, args in ((c.speedStop, (self.cfg.safety.stop_decel_mps2,)), (c.stopScript, ())):
                    try:
                        if not (self._rcv is not None and self._rcv.isConnected() and c.isConnected()):
                            break
                        fn(*args)
                    except Exception:  # noqa: BLE001 - closing must not raise; a failure is a lost connection
                        break
            self._disconnect_quietly()

    def _disconnect_quietly(self) -> None:
        for obj in (self._ctl, self._rcv):
            if obj is not None:
                try:
                    obj.disconnect()
                except Exception:  # noqa: BLE001, S110
                    pass
        self._ctl = self._rcv = None
        self._links.close()

    def __enter__(self) -> URRobot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ plumbing
    def _lost_error(self) -> RobotConnectionLost:
        return RobotConnectionLost(
            f"ur: the robot controller at {self.host} stopped answering ({self.lost}): the robot's own watchdog "
            f"stops it (no command for {1.0 / self.cfg.devices.ur_watchdog_min_hz:g} s, devices.ur_watchdog_min_hz). "
            "Check the network cable and the controller (is it on? a pendant message?), then run again")

    def _mark_lost(self, why: str) -> RobotConnectionLost:
        if self.lost is None:
            self.lost = why
        return self._lost_error()

    def _need(self, which: str) -> Any:
        """The interface ``which`` ("receive" or "control") if it is connected (the TCP connections first, see
        :class:`RtdeLinks`); for the control interface the receive interface must be connected too.
        RobotConnectionLost otherwise (and the robot is marked lost)."""
        if self.lost is not None:
            raise self._lost_error()
        if self._rcv is None or self._ctl is None:
            raise DeviceError(f"ur: not connected to {self.host} (the connection was closed, or it failed); "
                              "connect again")
        port = self.cfg.devices.ur_rtde_port
        broken = self._links.broken()
        if broken is not None:
            raise self._mark_lost(f"the RTDE connection to {self.host}:{port} was closed or reset, TCP {broken}")
        for name, obj in (("receive", self._rcv), ("control", self._ctl)):
            try:
                connected = obj.isConnected()
            except Exception as exc:  # noqa: BLE001
                raise self._mark_lost(f"the RTDE {name} interface failed: {exc}") from None
            if not connected:
                raise self._mark_lost(f"lost the RTDE {name} connection to {self.host}:{port}")
            if name == which:
                return obj
        return self._ctl  # pragma: no cover - which is "receive" or "control"

    def _call(self, name: str, fn: Any, *args: Any) -> Any:
        """One ur_rtde call; its exception is a lost connection (the arguments were checked before; ur_rtde
        raises only when a socket failed and its own reconnect failed too)."""
        try:
            return fn(*args)
        except Exception as exc:  # noqa: BLE001 - ur_rtde raises RuntimeError, boost errors, ...
            raise self._mark_lost(f"{name} failed: {exc}") from None

    def _status_text(self) -> str:
        with self._lock:
            r = self._rcv
            if r is None or self.lost is not None:
                return "robot state unavailable"
            try:
                mode, safety, rt = r.getRobotMode(), r.getSafetyMode(), r.getRuntimeState()
            except Exception:  # noqa: BLE001
                return "robot state unavailable"
        return (f"robot mode {db.ROBOT_MODE_NAMES.get(mode, mode)}, safety mode "
                f"{db.SAFETY_MODE_NAMES.get(safety, safety)}, program {_RUNTIME_NAMES.get(rt, rt)}")

    def _command(self, name: str, *args: Any) -> None:
        """The control interface's method ``name`` with ``args`` (both interfaces checked first)."""
        with self._lock:
            c = self._need("control")
            ok = self._call(name, getattr(c, name), *args)
            self._commanded = True
            self._last_sent = time.monotonic()
            if name in _STREAMING_STATE:
                self._streaming = _STREAMING_STATE[name]
        if not ok:
            raise DeviceError(f"ur: the controller at {self.host} refused {name} ({self._status_text()}); "
                              "clear a protective stop (dashboard 'unlock protective stop'), then run again")

    # ------------------------------------------------------------------ state in
    def robot_state(self) -> RobotState:
        """TCP pose and speed (base frame), running = robot mode RUNNING and safety mode NORMAL; the joints'
        positions (rad) and speeds (rad/s), RTDE ``actual_q`` / ``actual_qd``, read in the same locked block.

        In a cycle after one without a command it also kicks the watchdog (both interfaces checked first)."""
        with self._lock:
            r = self._need("receive")
            ts = self._call("getTimestamp", r.getTimestamp)
            for _attempt in range(self._state_attempts):
                # the fields of one packet: ur_rtde's getters each lock the received state, so a packet can land
                # between two of them; the timestamp before and after tells
                pose = np.asarray(self._call("getActualTCPPose", r.getActualTCPPose), dtype=float)
                twist = np.asarray(self._call("getActualTCPSpeed", r.getActualTCPSpeed), dtype=float)
                q = self._call("getActualQ", r.getActualQ)      # lists of six floats, kept as ur_rtde made them
                qd = self._call("getActualQd", r.getActualQd)
                mode = self._call("getRobotMode", r.getRobotMode)
                safety = self._call("getSafetyMode", r.getSafetyMode)
                ts_after = self._call("getTimestamp", r.getTimestamp)
                if ts_after == ts:
                    break
                ts = ts_after
                self.torn_reads += 1
            now = time.monotonic()
            if ts != self._last_ts:
                self._last_ts = ts
                self._last_arrival = now
            if not self._commanded:
                c = self._need("control")
                self._call("kickWatchdog", c.kickWatchdog)  # False (e.g. stopped): the next command says why
                self._last_sent = now
            self._commanded = False
            running = mode == ROBOT_MODE_RUNNING and safety == SAFETY_MODE_NORMAL
            status = "ok" if running else self._status_text()
        if pose.shape != (6,) or twist.shape != (6,):
            raise DeviceError(f"ur: {self.host} sent a TCP pose/speed of shape {pose.shape}/{twist.shape}, not (6,)")
        if len(q) != 6 or len(qd) != 6:
            raise DeviceError(f"ur: {self.host} sent {len(q)} joint positions and {len(qd)} joint speeds, not 6")
        return RobotState(t=self._last_arrival, tcp_pose=pose, tcp_twist=twist, running=running, status=status,
                          joint_positions=q, joint_velocities=qd)

    def kick_watchdog(self) -> None:
        """Feed the controller's watchdog in a cycle that sends no command."""
        self._command("kickWatchdog")

    def _get(self, name: str) -> Any:
        """The receive interface's getter ``name`` (the receive interface checked first)."""
        with self._lock:
            r = self._need("receive")
            return self._call(name, getattr(r, name))

    def joint_positions(self) -> np.ndarray:
        return np.asarray(self._get("getActualQ"), dtype=float)

    def robot_mode(self) -> int:
        return int(self._get("getRobotMode"))

    def safety_mode(self) -> int:
        return int(self._get("getSafetyMode"))

    def safety_status_bits(self) -> int:
        return int(self._get("getSafetyStatusBits"))

    def runtime_state(self) -> int:
        return int(self._get("getRuntimeState"))

    def controller_timestamp(self) -> float:
        """Controller time of the newest state, s (RTDE ``timestamp``)."""
        return float(self._get("getTimestamp"))

    def tcp_force(self) -> np.ndarray:
        """The controller's ``actual_TCP_force`` (base frame, about the TCP, payload-compensated)."""
        return np.asarray(self._get("getActualTCPForce"), dtype=float)

    # ------------------------------------------------------------------ commands out
    def speedl(self, twist_base: Sequence[float], accel: float) -> None:
        """speedL: TCP twist (base frame, m/s and rad/s) held until the next command."""
        v = _vec6(twist_base, "speedl twist")
        a = _positive(accel, "speedl acceleration (m/s²)", _TOOL_ACCEL_MAX)
        self._command("speedL", v, a, 0.0)

    def speed_stop(self, decel: float) -> None:
        """speedStop: decelerate the TCP to rest at ``decel`` m/s²."""
        a = _positive(decel, "speed_stop deceleration (m/s²)", _TOOL_ACCEL_MAX)
        self._command("speedStop", a)

    def movel(self, pose: Sequence[float], speed: float, accel: float) -> None:
        """moveL to ``pose`` (x, y, z, rx, ry, rz; base frame); returns when the move has finished."""
        p = _vec6(pose, "movel pose")
        self._command("moveL", p, _positive(speed, "movel speed (m/s)"),
                      _positive(accel, "movel acceleration (m/s²)"), True)
        self._wait_async("moveL")

    def movej(self, q: Sequence[float], speed: float, accel: float) -> None:
        """moveJ to joint angles ``q`` (rad); returns when the move has finished."""
        qq = _vec6(q, "movej joint angles")
        self._command("moveJ", qq, _positive(speed, "movej speed (rad/s)"),
                      _positive(accel, "movej acceleration (rad/s²)"), True)
        self._wait_async("moveJ")

    def _wait_async(self, name: str) -> None:
        """Wait for an asynchronous move, kicking the watchdog every RTDE period.

        A synchronous ur_rtde move sends nothing while it waits, so the armed watchdog (no command-register
        update for 1/min_hz s) would stop the script in any move longer than that; hence async + kicks.
        """
        period = 1.0 / self.frequency_hz
        deadline = time.monotonic() + self.cfg.devices.ur_move_timeout_s
        while True:
            with self._lock:
                c = self._need("control")
                progress = self._call("getAsyncOperationProgress", c.getAsyncOperationProgress)
                if progress < 0:
                    break
                if time.monotonic() > deadline:
                    self._call("stopL", c.stopL, self.cfg.safety.stop_decel_mps2)
                    raise DeviceError(f"ur: {name} on {self.host} did not finish within "
                                      f"{self.cfg.devices.ur_move_timeout_s} s (devices.ur_move_timeout_s); stopped")
                self._call("kickWatchdog", c.kickWatchdog)
                self._last_sent = time.monotonic()
            time.sleep(period)
        self._commanded = True
        if not (self._get("getRobotMode") == ROBOT_MODE_RUNNING
                and self._get("getSafetyMode") == SAFETY_MODE_NORMAL
                and self._get("getRuntimeState") == RUNTIME_PLAYING):
            raise DeviceError(f"ur: {name} on {self.host} was cut short ({self._status_text()})")

    def zero_ft(self) -> None:
        """zeroFtSensor: zero the controller's TCP force (not the Robotiq)."""
        self._command("zeroFtSensor")
