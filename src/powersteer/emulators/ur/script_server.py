"""The emulated controller's script ports (TCP 30001/30002/30003) and ur_rtde's control script.

A complete program (``def name(): ... end`` or ``sec``) replaces the running one. ur_rtde's control script
(``def rtde_control():``) is not executed line by line; instead :class:`RtdeControlScript` runs, once per
controller cycle, what that script's main loop does with the command registers: the command code in
``input_int_register_0`` (+ the script's register offset), the ready (1) / done (2) handshake in
``output_int_register_0``, and for the commands the driver uses (speedL 10, speedStop 15, moveL 3, moveJ 1,
zeroFtSensor 8, setWatchdog 35, getTCPOffset 40, the watchdog kick 99, stopScript 255) the same effect on
the twin's arm as the script has on a robot. Other programs (and single script lines) are recorded and not run:
the script ports do not parse URScript, so ``set_tcp(p[...])`` sent there does not change the TCP, and neither
does ur_rtde's setTcp (29), which is acknowledged and logged: the twin's TCP is its tool's
(:func:`~powersteer.emulators.ur.controller.flange_tcp_offset`), the point its arm is controlled about.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

import numpy as np

from powersteer.emulators.ur.common import DONE, READY, REALTIME_COMMANDS, Conn, RuntimeState, ScriptCommand

if TYPE_CHECKING:
    from powersteer.emulators.ur.controller import UrEmulator


class RtdeControlScript:
    """What ur_rtde 1.6.5's ``rtde_control.script`` does each ``sync()``, for the commands listed in the
    module docstring. Main loop (read from the uploaded script): ``cmd = read_input_integer_reg(0)``; a
    realtime code is processed and answered with ready; ``0`` clears ``executing_cmd`` and answers ready;
    any other code is processed once (``executing_cmd``) and answered with done (after a synchronous move
    has finished); 255 ends the program. Register numbers are relative to the script's register offset
    (0, or 24 with ur_rtde's upper-range flag).
    """

    def __init__(self, emu: UrEmulator, offset: int) -> None:
        self.emu = emu
        self.off = offset
        self.executing = False
        self.waiting_move = False
        self.speeding = False
        self.speed_target = (0.0,) * 6
        self.speed_accel = 0.25
        self.async_move = False
        self._async_wr_count = 0
        self._async_op_id = 0
        self._write_async_progress(-1)  # reset_async_progress()
        emu.out_int[offset] = READY  # signal_ready() before the loop

    def _write_async_progress(self, value: int) -> None:
        """The script's async progress register (output int 2): bits 24-30 operation id, 16-23 write count,
        15 running, 0-14 progress; a value < 0 means the operation finished."""
        self._async_wr_count = (self._async_wr_count + 1) % 128
        if value == 0:
            self._async_op_id = (self._async_op_id + 1) % 128
        reg = self._async_wr_count * 65536 + self._async_op_id * 16777216
        if value >= 0:
            reg += min(value, 32767) + 32768
        self.emu.out_int[self.off + 2] = reg

    def cycle(self, t: float) -> bool:
        """One sync(); False when the program ends."""
        emu, off = self.emu, self.off
        twin = emu.hub.twin
        if self.waiting_move:
            if not twin.robot.running:
                self.waiting_move = False  # the move was cut short (protective stop): the program stops
                return False
            if twin.robot.move_done():
                self.waiting_move = False
                emu.out_int[off] = DONE
            return True
        if self.async_move and (twin.robot.move_done() or not twin.robot.running):
            self.async_move = False
            self._write_async_progress(-1)  # signal_async_operation_finished()
        cmd = emu.in_int[off]
        if cmd in REALTIME_COMMANDS:
            self._process(cmd, t)
            emu.out_int[off] = READY
        elif cmd == ScriptCommand.NO_CMD:
            self.executing = False
            emu.out_int[off] = READY
        elif not self.executing:
            self.executing = True
            if not self._process(cmd, t):
                return False
            if not self.waiting_move:
                emu.out_int[off] = DONE
        if self.speeding:
            twin.speedl(np.asarray(self.speed_target), self.speed_accel)
        return True

    def _d(self, i: int) -> float:
        return self.emu.in_double[self.off + i]

    def _process(self, cmd: int, t: float) -> bool:
        emu, twin = self.emu, self.emu.hub.twin
        robot = twin.robot
        emu.commands_seen[cmd] = emu.commands_seen.get(cmd, 0) + 1
        if cmd == ScriptCommand.SPEEDL:
            self.speed_target = tuple(self._d(i) for i in range(6))
            a = self._d(6)
            self.speed_accel = a if a > 0.0 else self.speed_accel
            self.speeding = True
        elif cmd == ScriptCommand.SPEED_STOP:
            self.speeding = False
            a = self._d(0)
            if robot.running:
                twin.speed_stop(a if a > 0.0 else emu.program_stop_decel)
        elif cmd in (ScriptCommand.STOPL, ScriptCommand.STOPJ):
            self.speeding = False
            if robot.running:
                twin.speed_stop(emu.program_stop_decel if self._d(0) <= 0.0 else self._d(0))
        elif cmd in (ScriptCommand.MOVEL, ScriptCommand.MOVEJ):
            self.speeding = False
            target = np.array([self._d(i) for i in range(6)])
            speed, accel = self._d(6), self._d(7)
            asynchronous = emu.in_int[self.off + 1] == 1
            if self.async_move:  # stop_async_move(): the killed thread cannot signal, so it is done here
                self.async_move = False
                self._write_async_progress(-1)
            try:
                if cmd == ScriptCommand.MOVEL:
                    robot.start_movel(target, speed, accel)
                else:
                    robot.start_movej(target, speed, accel)
            except ValueError as exc:  # the script would raise a runtime error and stop
                emu.log(f"{'moveL' if cmd == ScriptCommand.MOVEL else 'moveJ'} failed: {exc}")
                return False
            self.waiting_move = not asynchronous
            if asynchronous:
                self.async_move = True
                self._write_async_progress(0)  # signal_async_operation_started()
        elif cmd == ScriptCommand.ZERO_FT_SENSOR:
            emu.zero_ftsensor()
        elif cmd == ScriptCommand.GET_TCP_OFFSET:  # the script: pose_to_output_float_registers(0, get_tcp_offset())
            for i, v in enumerate(emu.tcp_offset):
                emu.out_double[self.off + i] = v
        elif cmd == ScriptCommand.SET_TCP:
            # the script runs set_tcp(pose); the twin's TCP is its tool's (the control point of its arm), so the
            # emulator keeps it and says so
            pose = [self._d(i) for i in range(6)]
            emu.log(f"setTcp({pose}) not modelled: the TCP stays the twin's tool TCP {list(emu.tcp_offset)}")
        elif cmd == ScriptCommand.SET_WATCHDOG:
            emu.set_watchdog(self._d(0), t)
        elif cmd == ScriptCommand.PROTECTIVE_STOP:
            emu.protective_stop()
        elif cmd == ScriptCommand.STOP_SCRIPT:
            emu.log("Received stop script!")
            return False
        return True  # codes the emulator does not model are acknowledged without effect


class ScriptServer:
    """The script ports of one controller (``ctl``): programs received, and the one that runs."""

    _DEF = re.compile(r"^(?:def|sec)\s+(\w+)\s*\(\s*\)\s*:\s*$")

    def __init__(self, ctl: UrEmulator) -> None:
        self.ctl = ctl

    def serve(self, conn: Conn) -> None:
        buf = ""
        while not conn.closed:
            data = conn.sock.recv(65536)
            if not data:
                return
            buf += data.decode("utf-8", "replace")
            buf = self._consume_programs(buf)

    def _consume_programs(self, buf: str) -> str:
        """Start every complete program in ``buf``; return the unfinished rest."""
        while True:
            lines = buf.split("\n")
            if len(lines) < 2:
                return buf
            first = 0
            while first < len(lines) - 1 and not lines[first].strip():
                first += 1
            if first >= len(lines) - 1:
                return "\n".join(lines[first:])
            m = self._DEF.match(lines[first].rstrip())
            if m is None:  # a single command line
                text = lines[first].strip()
                self.ctl.scripts.append(text)
                self.ctl.log(f"script line received and not run: {text[:80]}")
                buf = "\n".join(lines[first + 1 :])
                continue
            end = None
            for i in range(first + 1, len(lines) - 1):
                if lines[i].rstrip() == "end":
                    end = i
                    break
            if end is None:
                return buf
            text = "\n".join(lines[first : end + 1]) + "\n"
            self.ctl.scripts.append(text)
            self.start_program(m.group(1), text)
            buf = "\n".join(lines[end + 1 :])

    def start_program(self, name: str, text: str) -> None:
        ctl = self.ctl
        with ctl.hub.lock:
            if ctl.runtime_state == RuntimeState.PLAYING:
                ctl.stop_program("a new program replaced it")
            ctl.program_name = name
            if name == "rtde_control":
                # ur_rtde injects the offset after the marker comment: "reg_offset_int = # int register offset\n0"
                m = re.search(r"reg_offset_int\s*=\s*(?:#[^\n]*\n)?\s*(\d+)", text)
                off = int(m.group(1)) if m else 0
                if off not in (0, 24):
                    off = 0
                ctl.script = RtdeControlScript(ctl, off)
                ctl.runtime_state = RuntimeState.PLAYING
            else:
                ctl.log(f"program {name!r} received; the emulator runs only ur_rtde's rtde_control script")
