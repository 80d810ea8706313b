"""UR dashboard server (TCP 29999): request lines and reply text, as pure functions.

ASCII, one command per line ending ``\\n``, one reply line per command; the server greets with a banner line
on connect, which ur_rtde's ``DashboardClient::connect`` reads first. Replies follow the patterns clients
match (Universal Robots Client Library ``dashboard_client_implementation_g5.cpp`` ``g_command_list``; ur_rtde
``dashboard_client.cpp``), for example ``Robotmode: RUNNING``, ``Program running: true``,
``(STOPPED|PLAYING|PAUSED) <program>``, ``URSoftware 5.11.1.108318 (...)`` and ``true``/``false`` for
``is in remote control``.

Unconfirmed details (no source found): the program name printed after the ``programState`` word when no
program is loaded (``<unnamed>`` is used here), and the exact failure texts (``Failed to execute: play``,
``File not found: ...``, ``could not understand: '...'``), which no client here parses beyond "not the
success text".
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from enum import Enum

from ._stream import LineStreamDecoder

__all__ = [
    "BANNER",
    "ROBOT_MODE_NAMES",
    "SAFETY_MODE_NAMES",
    "PROGRAM_STATES",
    "Command",
    "Request",
    "RobotStatus",
    "parse_request",
    "format_reply",
    "encode_line",
    "LineDecoder",
    "parse_robotmode",
    "parse_safetymode",
    "parse_safetystatus",
    "parse_program_state",
    "parse_running",
    "parse_bool_reply",
    "parse_polyscope_version",
]

BANNER = "Connected: Universal Robots Dashboard Server"

#: robot_mode values (URCL ur/datatypes.h; ur_rtde rtde_receive_interface.h).
ROBOT_MODE_NAMES: dict[int, str] = {
    -1: "NO_CONTROLLER",
    0: "DISCONNECTED",
    1: "CONFIRM_SAFETY",
    2: "BOOTING",
    3: "POWER_OFF",
    4: "POWER_ON",
    5: "IDLE",
    6: "BACKDRIVE",
    7: "RUNNING",
    8: "UPDATING_FIRMWARE",
}
#: safety_mode / safety_status values 1..9 (URCL ur/datatypes.h; more exist on newer controllers).
SAFETY_MODE_NAMES: dict[int, str] = {
    1: "NORMAL",
    2: "REDUCED",
    3: "PROTECTIVE_STOP",
    4: "RECOVERY",
    5: "SAFEGUARD_STOP",
    6: "SYSTEM_EMERGENCY_STOP",
    7: "ROBOT_EMERGENCY_STOP",
    8: "VIOLATION",
    9: "FAULT",
}
PROGRAM_STATES = ("STOPPED", "PLAYING", "PAUSED")


class Command(Enum):
    """Dashboard commands, valued by their request text."""

    LOAD_INSTALLATION = "load installation"
    LOAD = "load"
    PLAY = "play"
    STOP = "stop"
    PAUSE = "pause"
    QUIT = "quit"
    SHUTDOWN = "shutdown"
    RUNNING = "running"
    ROBOTMODE = "robotmode"
    GET_LOADED_PROGRAM = "get loaded program"
    POPUP = "popup"
    CLOSE_POPUP = "close popup"
    ADD_TO_LOG = "addToLog"
    IS_PROGRAM_SAVED = "isProgramSaved"
    PROGRAM_STATE = "programState"
    POLYSCOPE_VERSION = "PolyscopeVersion"
    VERSION = "version"
    POWER_ON = "power on"
    POWER_OFF = "power off"
    BRAKE_RELEASE = "brake release"
    SAFETYMODE = "safetymode"
    SAFETYSTATUS = "safetystatus"
    UNLOCK_PROTECTIVE_STOP = "unlock protective stop"
    CLOSE_SAFETY_POPUP = "close safety popup"
    RESTART_SAFETY = "restart safety"
    IS_IN_REMOTE_CONTROL = "is in remote control"
    GET_SERIAL_NUMBER = "get serial number"
    GET_ROBOT_MODEL = "get robot model"
    GET_OPERATIONAL_MODE = "get operational mode"
    UNKNOWN = ""


#: Commands followed by an argument (the rest of the line).
_WITH_ARGUMENT = {Command.LOAD, Command.LOAD_INSTALLATION, Command.POPUP, Command.ADD_TO_LOG}
#: Longest text first: "load installation" wins over "load", "close safety popup" over "close popup".
_BY_TEXT = sorted(
    ((c.value.lower(), c) for c in Command if c is not Command.UNKNOWN), key=lambda p: len(p[0]), reverse=True
)


@dataclass(frozen=True)
class Request:
    command: Command
    argument: str = ""
    line: str = ""


def parse_request(line: str | bytes) -> Request:
    """One request line (with or without its ``\\n``) -> :class:`Request`. Never raises on text input.

    Command words match case-insensitively; an unrecognised line gives ``Command.UNKNOWN``.
    """
    if isinstance(line, bytes | bytearray):
        line = bytes(line).decode("utf-8", errors="replace")
    text = line.strip()
    low = text.lower()
    for word, cmd in _BY_TEXT:
        if cmd in _WITH_ARGUMENT:
            if low == word or low.startswith(word + " "):
                return Request(cmd, text[len(word) :].strip(), text)
        elif low == word:
            return Request(cmd, "", text)
    return Request(Command.UNKNOWN, "", text)


@dataclass
class RobotStatus:
    """What the dashboard's replies depend on."""

    robot_mode: str = "RUNNING"
    safety_mode: str = "NORMAL"
    safety_status: str = "NORMAL"
    program_state: str = "STOPPED"  # STOPPED | PLAYING | PAUSED
    loaded_program: str = ""  # path of the loaded .urp, "" = none
    program_saved: bool = True
    polyscope_version: str = "5.11.1.108318"
    polyscope_build: str = ""  # e.g. "Nov 15 2021", printed in parentheses when given
    remote_control: bool = True
    serial_number: str = "20185500000"  # URCL expects the reply to start with "20"
    robot_model: str = "UR5"
    operational_mode: str = "NONE"  # NONE | MANUAL | AUTOMATIC
    available_programs: frozenset[str] | None = field(default=None)  # None: any program loads

    def __post_init__(self) -> None:
        if self.program_state not in PROGRAM_STATES:
            raise ValueError(
                f"program_state {self.program_state!r} must be one of {', '.join(PROGRAM_STATES)}"
            )


def _program_name(path: str) -> str:
    return path.rsplit("/", 1)[-1] if path else "<unnamed>"


def format_reply(request: Request, status: RobotStatus) -> str:
    """The reply line (without ``\\n``) a dashboard server gives to ``request`` in ``status``.

    Pure: it does not change ``status``; an emulator applies the command's effect itself.
    """
    c = request.command
    arg = request.argument
    s = status
    if c is Command.POWER_ON:
        return "Powering on"
    if c is Command.POWER_OFF:
        return "Powering off"
    if c is Command.BRAKE_RELEASE:
        return "Brake releasing"
    if c is Command.PLAY:
        return "Starting program" if s.loaded_program else "Failed to execute: play"
    if c is Command.STOP:
        return "Stopped" if s.loaded_program else "Failed to execute: stop"
    if c is Command.PAUSE:
        return "Pausing program" if s.program_state == "PLAYING" else "Failed to execute: pause"
    if c is Command.UNLOCK_PROTECTIVE_STOP:
        return "Protective stop releasing"
    if c is Command.CLOSE_SAFETY_POPUP:
        return "closing safety popup"
    if c is Command.RESTART_SAFETY:
        return "Restarting safety"
    if c is Command.SAFETYSTATUS:
        return f"Safetystatus: {s.safety_status}"
    if c is Command.SAFETYMODE:
        return f"Safetymode: {s.safety_mode}"
    if c is Command.ROBOTMODE:
        return f"Robotmode: {s.robot_mode}"
    if c is Command.PROGRAM_STATE:
        return f"{s.program_state} {_program_name(s.loaded_program)}"
    if c is Command.RUNNING:
        return f"Program running: {'true' if s.program_state == 'PLAYING' else 'false'}"
    if c is Command.POLYSCOPE_VERSION:
        return f"URSoftware {s.polyscope_version}" + (f" ({s.polyscope_build})" if s.polyscope_build else "")
    if c is Command.VERSION:
        return s.polyscope_version
    if c is Command.IS_IN_REMOTE_CONTROL:
        return "true" if s.remote_control else "false"
    if c is Command.LOAD:
        if not arg:
            return "File not found: "
        if s.available_programs is not None and arg not in s.available_programs:
            return f"File not found: {arg}"
        return f"Loading program: {arg}"
    if c is Command.LOAD_INSTALLATION:
        return f"Loading installation: {arg}"
    if c is Command.GET_LOADED_PROGRAM:
        return f"Loaded program: {s.loaded_program}" if s.loaded_program else "No program loaded"
    if c is Command.IS_PROGRAM_SAVED:
        return f"{'true' if s.program_saved else 'false'} {_program_name(s.loaded_program)}"
    if c is Command.GET_SERIAL_NUMBER:
        return s.serial_number
    if c is Command.GET_ROBOT_MODEL:
        return s.robot_model
    if c is Command.GET_OPERATIONAL_MODE:
        return s.operational_mode
    if c is Command.POPUP:
        return "showing popup"
    if c is Command.CLOSE_POPUP:
        return "closing popup"
    if c is Command.ADD_TO_LOG:
        return "Added log message"
    if c is Command.SHUTDOWN:
        return "Shutting down"
    if c is Command.QUIT:
        return "Disconnected"
    return f"could not understand: '{request.line}'"


def encode_line(text: str) -> bytes:
    """A request or reply line on the wire (``\\n``-terminated UTF-8)."""
    if "\n" in text:
        raise ValueError("a dashboard line must not contain a newline; send one command per line")
    return text.encode("utf-8") + b"\n"


class LineDecoder(LineStreamDecoder[str]):
    """Splits a dashboard byte stream into lines (``\\n``; a trailing ``\\r`` is dropped).

    A line longer than ``max_line`` bytes counts in ``frames_bad`` and its bytes, up to the next ``\\n``, are
    discarded. Undecodable UTF-8 is replaced, never raised.
    """

    def __init__(self, max_line: int = 4096) -> None:
        if max_line < 1:
            raise ValueError("max_line must be at least 1")
        super().__init__(max_line)

    def _line(self, line: bytes, out: list[str]) -> None:
        out.append(line.rstrip(b"\r").decode("utf-8", errors="replace"))
        self.frames_ok += 1


# --------------------------------------------------------------------------------------------
# Client side: read values out of replies
# --------------------------------------------------------------------------------------------
def _after(prefix: str, reply: str) -> str:
    r = reply.strip()
    if not r.startswith(prefix):
        raise ValueError(f"dashboard reply {reply!r} does not start with {prefix!r}")
    return r[len(prefix) :].strip()


def parse_robotmode(reply: str) -> str:
    """``"Robotmode: RUNNING"`` -> ``"RUNNING"``."""
    return _after("Robotmode:", reply)


def parse_safetymode(reply: str) -> str:
    return _after("Safetymode:", reply)


def parse_safetystatus(reply: str) -> str:
    return _after("Safetystatus:", reply)


def parse_program_state(reply: str) -> tuple[str, str]:
    """``"PLAYING scan.urp"`` -> ``("PLAYING", "scan.urp")``."""
    word, _, rest = reply.strip().partition(" ")
    if word not in PROGRAM_STATES:
        raise ValueError(
            f"dashboard programState reply {reply!r}: expected one of {', '.join(PROGRAM_STATES)}"
        )
    return word, rest.strip()


def parse_running(reply: str) -> bool:
    return parse_bool_reply(_after("Program running:", reply))


def parse_bool_reply(reply: str) -> bool:
    """``"true"``/``"false"`` (case-insensitive; the first word counts, as in ``isProgramSaved``)."""
    word = reply.strip().split(" ", 1)[0].lower()
    if word not in ("true", "false"):
        raise ValueError(f"dashboard reply {reply!r} is not true/false")
    return word == "true"


_VERSION_RE = re.compile(r"(\d+)\.(\d+)\.(\d+)(?:\.(\d+))?")


def parse_polyscope_version(reply: str) -> tuple[int, ...]:
    """``"URSoftware 5.11.1.108318 (Nov 15 2021)"`` -> ``(5, 11, 1, 108318)``."""
    m = _VERSION_RE.search(reply)
    if m is None:
        raise ValueError(f"dashboard reply {reply!r} carries no version number x.y.z[.build]")
    return tuple(int(g) for g in m.groups() if g is not None)
