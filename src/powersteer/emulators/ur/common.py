"""What the emulated UR controller's servers share: the controller's mode codes and constants, the loopback
address checks, and one client connection (:class:`Conn`)."""

from __future__ import annotations

import ipaddress
import os
import re
import socket
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

GENERATIONS = ("e-series", "cb3")
#: controller cycle and RTDE output cap (protocols.md §1.6)
MAX_RTDE_HZ = {"e-series": 500.0, "cb3": 125.0}


class RobotMode:
    """RTDE ``robot_mode`` values (protocols.md §1.4)."""

    POWER_OFF = 3
    IDLE = 5
    RUNNING = 7


class SafetyMode:
    """RTDE ``safety_mode`` values (protocols.md §1.4)."""

    NORMAL = 1
    PROTECTIVE_STOP = 3


class RuntimeState:
    """RTDE ``runtime_state`` values (protocols.md §1.4)."""

    STOPPING = 0
    STOPPED = 1
    PLAYING = 2
    PAUSING = 3
    PAUSED = 4
    RESUMING = 5


class ScriptCommand:
    """Command codes of ur_rtde 1.6.5's control script (its ``process_cmd``; ur_rtde ``RobotCommand::Type``)."""

    NO_CMD = 0
    MOVEJ = 1
    MOVEL = 3
    ZERO_FT_SENSOR = 8
    SPEEDJ = 9
    SPEEDL = 10
    SERVOJ = 11
    SPEED_STOP = 15
    SET_TCP = 29
    PROTECTIVE_STOP = 31
    STOPL = 33
    STOPJ = 34
    SET_WATCHDOG = 35
    GET_TCP_OFFSET = 40
    WATCHDOG = 99
    STOP_SCRIPT = 255


#: codes the script's main loop treats as "realtime": processed every cycle and answered with ready (1),
#: not with done (2) (ur_rtde 1.6.5 rtde_control.script main loop)
REALTIME_COMMANDS = frozenset({24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71})
READY = 1  # UR_CONTROLLER_RDY_FOR_CMD
DONE = 2  # UR_CONTROLLER_DONE_WITH_CMD

# robot_status_bits / safety_status_bits (protocols.md §1.4)
_RS_POWER_ON = 1 << 0
_RS_PROGRAM_RUNNING = 1 << 1
_SS_NORMAL = 1 << 0
_SS_PROTECTIVE_STOPPED = 1 << 2

_JOINT_MODE_RUNNING = 253  # URCL ur/datatypes.h JointMode::JOINT_RUNNING_MODE
_G = 9.81  # m/s², as the twin and SPEC §3.3 use

_ZERO_BY_TYPE: dict[str, Any] = {
    "BOOL": False,
    "UINT8": 0,
    "UINT32": 0,
    "UINT64": 0,
    "INT32": 0,
    "DOUBLE": 0.0,
    "VECTOR3D": (0.0, 0.0, 0.0),
    "VECTOR6D": (0.0,) * 6,
    "VECTOR6INT32": (0,) * 6,
    "VECTOR6UINT32": (0,) * 6,
}

#: output fields that exist only on e-Series controllers (RTDE guide outputs table: the tool output modes
#: 5.2.0, protocols.md §1.4: ft_raw_wrench 5.9+)
_ESERIES_ONLY_OUTPUTS = frozenset(
    {"ft_raw_wrench", "tool_output_mode", "tool_digital_output0_mode", "tool_digital_output1_mode"}
)

#: tool I/O modes (URScript set_tool_output_mode / set_tool_digital_output_mode; the RTDE inputs of the same
#: names): output mode 0 = digital outputs, 1 = dual pin power; digital output mode 1 = sinking (NPN),
#: 2 = sourcing (PNP), 3 = push/pull
TOOL_OUTPUT_MODES = frozenset({0, 1})
TOOL_DIGITAL_OUTPUT_MODES = frozenset({1, 2, 3})
#: the modes the emulated controller starts with: digital outputs, both sinking (NPN) (assumed: PolyScope's
#: installation default; a real controller reports what its installation sets)
TOOL_OUTPUT_MODE_DEFAULT = 0
TOOL_DIGITAL_OUTPUT_MODE_DEFAULT = 1

_INT_IN = re.compile(r"^input_int_register_(\d+)$")
_DOUBLE_IN = re.compile(r"^input_double_register_(\d+)$")
_BIT_IN = re.compile(r"^input_bit_register_(\d+)$")
_INT_OUT = re.compile(r"^output_int_register_(\d+)$")
_DOUBLE_OUT = re.compile(r"^output_double_register_(\d+)$")
_BIT_OUT = re.compile(r"^output_bit_register_(\d+)$")


def _parse_version(text: str) -> tuple[int, int, int, int]:
    parts = tuple(int(p) for p in text.split("."))
    if len(parts) != 4:
        raise ValueError(f"UR version {text!r} must be major.minor.bugfix.build")
    return parts  # type: ignore[return-value]


def _check_host(host: str, allow_remote: bool) -> str:
    if host == "localhost":
        return "127.0.0.1"
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:
        raise ValueError(f"UrEmulator host {host!r} is not an IP address; use a loopback address such as "
                         "127.0.0.2") from None
    if not addr.is_loopback and not allow_remote:
        raise ValueError(
            f"UrEmulator host {host} is not a loopback address: an emulator on a LAN address can be mistaken "
            "for the robot. Use 127.x.y.z, or pass allow_remote=True if you really mean it"
        )
    return host


def free_loopback_host(ports: Iterable[int] = (29999, 30001, 30002, 30003, 30004), start: int | None = None) -> str:
    """A 127.x.y.z address on which all ``ports`` are free now (for parallel tests; ur_rtde fixes its ports).

    Candidates start from the pytest-xdist worker number and the process id (``start`` overrides), so
    concurrent test runs rarely probe the same address; each is checked by binding every port.
    """
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    w = int(re.sub(r"\D", "", worker) or 0)
    base = (os.getpid() * 7 + w * 1009) if start is None else start
    ports = tuple(ports)
    for k in range(2000):
        n = (base + k * 37) % (200 * 250)
        host = f"127.{20 + w % 200}.{n // 250}.{2 + n % 250}"
        socks = []
        try:
            for p in ports:
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                socks.append(s)
                s.bind((host, p))
            return host
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError(f"no loopback address with ports {ports} free (tried 2000 under 127.{20 + w % 200}.x.y)")


# ------------------------------------------------------------------------------------------------
# Connections
# ------------------------------------------------------------------------------------------------
@dataclass(eq=False)
class Conn:
    sock: socket.socket
    kind: str
    peer: str
    send_lock: threading.Lock = field(default_factory=threading.Lock)
    pending: bytes = b""
    closed: bool = False

    def send_reply(self, data: bytes) -> None:
        """Blocking send from the connection's own thread (flushes a partly sent stream package first)."""
        with self.send_lock:
            if self.pending:
                self.sock.sendall(self.pending)
                self.pending = b""
            self.sock.sendall(data)

    def send_stream(self, data: bytes) -> bool:
        """Non-blocking send from the hub thread; False if the package was dropped (client not reading)."""
        if not self.send_lock.acquire(blocking=False):
            return False
        try:
            if self.pending:
                n = self.sock.send(self.pending, socket.MSG_DONTWAIT)
                self.pending = self.pending[n:]
                if self.pending:
                    return False
            n = self.sock.send(data, socket.MSG_DONTWAIT)
            if n < len(data):
                self.pending = data[n:]
            return True
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            self.closed = True
            return False
        finally:
            self.send_lock.release()

    def close(self) -> None:
        self.closed = True
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        try:
            self.sock.close()
        except OSError:
            pass

