"""A UR controller on loopback, backed by the digital twin: RTDE (30004), dashboard (29999), script ports.

:class:`UrEmulator` serves the wire protocols a UR controller speaks, on the UR's fixed ports of one loopback
address, so that the *unmodified* clients of a real robot (ur_rtde's ``RTDEReceiveInterface`` and
``RTDEControlInterface``, UR's Python RTDE client) drive the twin's arm:

* **RTDE, TCP 30004** (protocol v2; v1 requests are answered in the v1 layout). ``'v'`` reports URControl
  5.x (e-Series) or 3.x (CB3). Output recipes are answered by field name with the real types
  (:data:`powersteer.protocols.rtde.OUTPUT_FIELDS`; ``NOT_FOUND`` for unknown names; ``ft_raw_wrench`` and
  the tool output modes only on e-Series) and streamed after ``'S'`` at the negotiated frequency, every
  ``floor(cycle_rate / frequency)`` controller cycles (RTDE guide). A frequency outside 1 Hz .. the
  controller's maximum (500 Hz e-Series, 125 Hz CB3; the guide: "must be between 1 and 125 Hz" on CB-Series,
  "can go up to 500 Hz" on e-Series) is refused: recipe id 0 with the field types (the guide does not say
  what a controller answers; see ``rtde_server``). ``'S'`` takes effect at the next controller cycle, which
  sends its acknowledgement; packages then go out on the recipe's cycle boundaries counted from that cycle,
  the first one full output period after the acknowledgement. Input recipes are numbered 1, 2, 3, ... per
  connection in arrival order (a refused one gets 0 and does not use a number); a register owned by another
  connection (or listed in ``fieldbus_registers``) is ``IN_USE``. Input packages are applied to the emulated
  registers and tool output modes.
* **Dashboard, TCP 29999**: banner, then one reply line per command (texts in
  :mod:`powersteer.protocols.dashboard`), with their effects (power, brakes, protective-stop unlock,
  play/stop/pause, load). ``safetystatus`` (5.4+) and ``is in remote control`` (5.6+) are not understood
  by the CB3 emulation.
* **Script ports 30001/30002/30003**: a complete program (``def name(): ... end``) replaces the running one.
  ur_rtde's control script (``def rtde_control():``) is not executed line by line; instead the emulator
  runs, once per controller cycle, what that script's main loop does with the command registers
  (:class:`~powersteer.emulators.ur.script_server.RtdeControlScript`): the command code in
  ``input_int_register_0`` (+ the script's register offset), the ready (1) / done (2) handshake in
  ``output_int_register_0``, and for the commands the driver uses (speedL 10, speedStop 15, moveL 3, moveJ 1,
  zeroFtSensor 8, setWatchdog 35, getTCPOffset 40, the watchdog kick 99, stopScript 255) the same effect on
  the twin's arm as the script has on a robot. Other programs are recorded and not run (the ports do not
  parse URScript: ``set_tcp`` there, and ur_rtde's setTcp 29, leave the TCP unchanged, logged).

What the twin does not model is reported as a zero of the right type (currents, voltages, temperatures,
digital I/O). ``tcp_offset`` is the twin's TCP (the probe tip) in the flange frame, as a controller whose
installation sets that TCP reports it, so ``actual_TCP_pose`` = forward kinematics of ``actual_q`` composed
with ``tcp_offset``; it does not change (see ``script_server`` on ``set_tcp``). ``tool_output_mode`` and
``tool_digital_output0/1_mode`` (e-Series) read back what RTDE inputs of the same names set (from
digital outputs, sinking).

``actual_TCP_force`` is the twin's wrist-sensor reading (the newest raw sample, so it has the sensor's rate,
noise and bias) with the payload's weight removed (payload = the twin's tool mass and centre of mass, as an
operator enters them in the installation), rotated into the base frame, torque taken about
the TCP point, minus the offset ``zero_ftsensor()`` stored — the UR convention "generalized forces in the
TCP, compensated for the payload". On a CB3 the real value is an estimate from joint currents (much worse,
protocols.md §1.4); the emulator reports the same sensor-based value for both. ``ft_raw_wrench`` (e-Series)
is the raw reading in the sensor frame, neither payload-compensated nor zeroed, in N and N·m (the real
units are unconfirmed).

Threads: one acceptor per port, one reader per connection; the streaming and the script run in the twin
hub's tick hook (under ``hub.lock``, after each twin cycle), which never blocks on a socket (a client that
does not read loses packages, as on a controller, which keeps only the newest).

Important for tests: ur_rtde's Python constructors hold the GIL while they wait for the controller, so an
emulator in the *same* process as an ur_rtde client deadlocks. Run the emulator in its own process
(:class:`powersteer.emulators.ur_process.UrEmulatorProcess`).

Modules: :mod:`.controller` (:class:`UrEmulator`: the controller state, sockets, per-cycle hook),
:mod:`.rtde_server`, :mod:`.dashboard_server`, :mod:`.script_server` (one per server) and :mod:`.common`.
"""

from __future__ import annotations

from powersteer.emulators.ur.common import (
    GENERATIONS,
    MAX_RTDE_HZ,
    RobotMode,
    RuntimeState,
    SafetyMode,
    ScriptCommand,
    _check_host,
    free_loopback_host,
)
from powersteer.emulators.ur.controller import UrEmulator

__all__ = [
    "UrEmulator",
    "free_loopback_host",
    "RobotMode",
    "SafetyMode",
    "RuntimeState",
    "ScriptCommand",
    "GENERATIONS",
    "MAX_RTDE_HZ",
    "_check_host",
]
