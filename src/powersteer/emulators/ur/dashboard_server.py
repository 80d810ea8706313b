"""The emulated controller's dashboard server (TCP 29999): banner, one reply line per command, and its effects.

Reply texts are :mod:`powersteer.protocols.dashboard`'s; the effects (power, brakes, protective-stop unlock,
play/stop/pause, load) change the controller's state. ``safetystatus`` (5.4+) and ``is in remote control``
(5.6+) are not understood by the CB3 emulation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from powersteer.emulators.ur.common import Conn, RobotMode, RuntimeState
from powersteer.protocols import dashboard as db

if TYPE_CHECKING:
    from powersteer.emulators.ur.controller import UrEmulator


class DashboardServer:
    """The dashboard of one controller (``ctl``)."""

    def __init__(self, ctl: UrEmulator) -> None:
        self.ctl = ctl

    def status(self) -> db.RobotStatus:
        ctl = self.ctl
        mode_names = {RobotMode.POWER_OFF: "POWER_OFF", RobotMode.IDLE: "IDLE", RobotMode.RUNNING: "RUNNING"}
        smode = db.SAFETY_MODE_NAMES[ctl.safety_mode()]
        state = {RuntimeState.PLAYING: "PLAYING", RuntimeState.PAUSED: "PAUSED"}.get(ctl.runtime_state, "STOPPED")
        running_name = f"{ctl.program_name}" if ctl.runtime_state != RuntimeState.STOPPED else ""
        return db.RobotStatus(
            robot_mode=mode_names[ctl.robot_mode()],
            safety_mode=smode,
            safety_status=smode,
            program_state=state,
            loaded_program=ctl.loaded_program or running_name,
            polyscope_version=".".join(str(v) for v in ctl.version),
            remote_control=True,
            robot_model="UR5",
        )

    def serve(self, conn: Conn) -> None:
        ctl = self.ctl
        conn.send_reply(db.encode_line(db.BANNER))
        dec = db.LineDecoder()
        while not conn.closed:
            data = conn.sock.recv(4096)
            if not data:
                return
            for line in dec.feed(data):
                req = db.parse_request(line)
                if ctl.generation == "cb3" and req.command in (db.Command.SAFETYSTATUS,
                                                               db.Command.IS_IN_REMOTE_CONTROL):
                    req = db.Request(db.Command.UNKNOWN, "", req.line)  # 5.4+ / 5.6+ commands
                with ctl.hub.lock:
                    reply = db.format_reply(req, self.status())
                    self._effect(req, reply)
                conn.send_reply(db.encode_line(reply))
                if req.command in (db.Command.QUIT, db.Command.SHUTDOWN):
                    return

    def _effect(self, req: db.Request, reply: str) -> None:
        ctl = self.ctl
        C = db.Command
        c = req.command
        twin = ctl.hub.twin
        if c is C.POWER_ON:
            ctl.powered = True
        elif c is C.POWER_OFF:
            if ctl.runtime_state != RuntimeState.STOPPED:
                ctl.stop_program("power off")
            ctl.powered = False
            ctl.brakes_released = False
        elif c is C.BRAKE_RELEASE:
            if ctl.powered:
                ctl.brakes_released = True
        elif c is C.UNLOCK_PROTECTIVE_STOP:
            if twin.robot.mode == "protective_stop":
                twin.unlock_protective_stop()
        elif c is C.STOP and reply == "Stopped":
            if ctl.runtime_state != RuntimeState.STOPPED:
                ctl.stop_program("dashboard stop")
        elif c is C.PAUSE and reply.startswith("Pausing"):
            if ctl.script is not None and twin.robot.running:
                twin.speed_stop(ctl.program_stop_decel)
            ctl.runtime_state = RuntimeState.PAUSED
        elif c is C.PLAY and reply.startswith("Starting"):
            if ctl.runtime_state == RuntimeState.PAUSED and ctl.script is not None:
                ctl.runtime_state = RuntimeState.PLAYING
            else:
                ctl.program_name = ctl.loaded_program.rsplit("/", 1)[-1]
                ctl.runtime_state = RuntimeState.PLAYING  # a .urp the emulator cannot run: it only "plays"
        elif c is C.LOAD and reply.startswith("Loading"):
            ctl.loaded_program = req.argument
