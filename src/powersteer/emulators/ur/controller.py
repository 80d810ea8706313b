"""The emulated UR controller: its state (registers, modes, program, watchdog, F/T zero), lifecycle, sockets
and the per-cycle hook; the servers are :mod:`.rtde_server`, :mod:`.dashboard_server` and :mod:`.script_server`.

See :mod:`powersteer.emulators.ur` for what the emulator serves and how.
"""

from __future__ import annotations

import math
import socket
import threading
from collections import deque
from collections.abc import Iterable
from typing import Any

import mujoco
import numpy as np

from powersteer.emulators.hub import TwinHub
from powersteer.emulators.ur.common import (
    _ESERIES_ONLY_OUTPUTS,
    _G,
    _JOINT_MODE_RUNNING,
    _RS_POWER_ON,
    _RS_PROGRAM_RUNNING,
    _SS_NORMAL,
    _SS_PROTECTIVE_STOPPED,
    GENERATIONS,
    MAX_RTDE_HZ,
    TOOL_DIGITAL_OUTPUT_MODE_DEFAULT,
    TOOL_OUTPUT_MODE_DEFAULT,
    Conn,
    RobotMode,
    RuntimeState,
    SafetyMode,
    _check_host,
    _parse_version,
)
from powersteer.emulators.ur.dashboard_server import DashboardServer
from powersteer.emulators.ur.rtde_server import RtdeServer
from powersteer.emulators.ur.script_server import RtdeControlScript, ScriptServer
from powersteer.protocols import rtde
from powersteer.twin import Twin
from powersteer.twin.robot import pose_from_site


def flange_tcp_offset(twin: Twin) -> tuple[float, ...]:
    """The pose of the twin's TCP site in its flange site (DH frame 6), as a UR TCP offset p[x, y, z, rx, ry, rz].

    Read from the twin's model (forward kinematics on a scratch copy of its state; the tool is rigid, so any
    joint angles give the same offset): with the default tool, the probe tip 0.2375 m along the flange z axis
    (twin.tool.wrist_sensor_offset_m + twin.tool.tcp_pos_m), flange orientation.
    """
    m, w = twin.model, twin.world
    d = mujoco.MjData(m)
    d.qpos[:] = twin.data.qpos
    mujoco.mj_kinematics(m, d)
    R_f = d.site_xmat[w.site_flange].reshape(3, 3)
    p = R_f.T @ (d.site_xpos[w.site_tcp] - d.site_xpos[w.site_flange])
    R = R_f.T @ d.site_xmat[w.site_tcp].reshape(3, 3)
    return tuple(pose_from_site(p, R.reshape(-1)).tolist())

class UrEmulator:
    """See the module docstring.

    ``generation`` defaults to the twin's ``robot.generation``; ``fieldbus_registers`` names input fields a
    (pretend) fieldbus owns, which every RTDE client then gets as ``IN_USE``.
    """

    def __init__(
        self,
        hub: TwinHub,
        host: str = "127.0.0.1",
        generation: str | None = None,
        *,
        allow_remote: bool = False,
        fieldbus_registers: Iterable[str] = (),
        history: int = 2000,
    ) -> None:
        cfg = hub.twin.cfg
        gen = generation if generation is not None else cfg.robot.generation
        if gen not in GENERATIONS:
            raise ValueError(f"UrEmulator generation {gen!r} must be one of {', '.join(GENERATIONS)}")
        self.hub = hub
        self.host = _check_host(host, allow_remote)
        self.generation = gen
        dc = cfg.devices
        self.ports = {
            "dashboard": dc.ur_dashboard_port,
            "primary": dc.ur_primary_port,
            "secondary": dc.ur_secondary_port,
            "realtime": dc.ur_realtime_port,
            "rtde": dc.ur_rtde_port,
        }
        vtext = dc.ur_emulator_eseries_version if gen == "e-series" else dc.ur_emulator_cb3_version
        self.version = _parse_version(vtext)
        self.max_hz = MAX_RTDE_HZ[gen]
        self.program_stop_decel = dc.ur_emulator_program_stop_decel_mps2
        self.output_fields = {
            k: v for k, v in rtde.OUTPUT_FIELDS.items() if gen == "e-series" or k not in _ESERIES_ONLY_OUTPUTS
        }
        self.fieldbus_registers = frozenset(fieldbus_registers)
        unknown = [n for n in self.fieldbus_registers if n not in rtde.INPUT_FIELDS]
        if unknown:
            raise ValueError(f"fieldbus_registers: unknown input fields {unknown}")
        tool = cfg.twin.tool
        self.payload_kg = tool.mass_kg
        self.payload_cog_sensor = np.asarray(tool.com_wrist_m, dtype=float)
        #: the TCP as the installation configures it: the pose of the twin's TCP (the probe tip) in the flange
        #: frame, p[x, y, z, rx, ry, rz] in m and rad (rotation vector); actual_TCP_pose = flange ∘ tcp_offset
        self.tcp_offset = flange_tcp_offset(hub.twin)

        # controller state (guarded by hub.lock)
        self.in_int = [0] * 48
        self.in_double = [0.0] * 48
        self.in_bits = 0  # bits 0..127
        self.out_int = [0] * 48
        self.out_double = [0.0] * 48
        self.out_bits = 0
        self.powered = True
        self.brakes_released = True
        self.runtime_state = RuntimeState.STOPPED
        self.program_name = ""
        self.loaded_program = ""
        self.script: RtdeControlScript | None = None
        self.scripts: list[str] = []  # every program received on a script port
        self.commands_seen: dict[int, int] = {}
        self.messages: deque[str] = deque(maxlen=200)
        self.watchdog_hz = 0.0
        self.watchdog_register = "input_int_register_0"
        self.watchdog_last_t = 0.0
        self.watchdog_trips = 0
        self.watchdog_trip: tuple[float, float] | None = None  # (last update, trip) of the latest trip, sim s
        self.ft_offset = np.zeros(6)
        self.tool_output_mode = TOOL_OUTPUT_MODE_DEFAULT
        self.tool_digital_output_mode = [TOOL_DIGITAL_OUTPUT_MODE_DEFAULT] * 2
        self.history: deque[tuple[float, tuple[float, ...], tuple[float, ...]]] = deque(maxlen=history)
        self._was_pstop = False

        self.rtde = RtdeServer(self)
        self.dashboard = DashboardServer(self)
        self.script_server = ScriptServer(self)
        self._conns: set[Conn] = set()
        self._conns_lock = threading.Lock()
        self._listeners: list[socket.socket] = []
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._started = False
        self._stall_timer: threading.Timer | None = None
        self._hooked = False

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> UrEmulator:
        if self._started:
            return self
        try:
            for kind, port in self.ports.items():
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                try:
                    s.bind((self.host, port))
                except OSError as exc:
                    s.close()
                    raise OSError(
                        f"UrEmulator: cannot bind {self.host}:{port} ({kind}): {exc}; another emulator or program "
                        "uses it: pick another loopback address (free_loopback_host())"
                    ) from None
                s.listen(8)
                s.settimeout(0.1)
                self._listeners.append(s)
                th = threading.Thread(target=self._accept_loop, args=(s, kind), name=f"ur-{kind}-accept",
                                      daemon=True)
                self._threads.append(th)
        except OSError:
            for s in self._listeners:
                s.close()
            self._listeners.clear()
            self._threads.clear()
            raise
        if not self._hooked:
            self.hub.on_tick(self._on_tick)
            self._hooked = True
        self._started = True
        for th in self._threads:
            th.start()
        self.hub.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._stall_timer is not None:
            self._stall_timer.cancel()
            self.hub.resume()
        for s in self._listeners:
            try:
                s.close()
            except OSError:
                pass
        self.disconnect_all()
        for th in self._threads:
            th.join(timeout=1.0)
        self._threads.clear()
        self._listeners.clear()
        self._started = False

    @property
    def stopping(self) -> bool:
        """True once :meth:`stop` was called (the servers' threads end)."""
        return self._stop.is_set()

    def __enter__(self) -> UrEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ fault hooks
    def stall(self, seconds: float) -> None:
        """Freeze the controller (no physics, no RTDE packages) for ``seconds`` of wall time."""
        if not (math.isfinite(seconds) and seconds > 0):
            raise ValueError(f"stall: seconds must be a positive number, got {seconds!r}")
        self.hub.pause()
        self._stall_timer = threading.Timer(seconds, self.hub.resume)
        self._stall_timer.daemon = True
        self._stall_timer.start()

    def protective_stop(self) -> None:
        """Raise a protective stop on the twin's arm (as a collision would)."""
        with self.hub.lock:
            robot = self.hub.twin.robot
            if robot.mode != "protective_stop":
                robot._protective_stop("protective stop (raised by the emulator)")

    def disconnect_all(self) -> None:
        """Drop every client connection (a cable pull / controller reboot, as the clients see it)."""
        with self._conns_lock:
            conns = list(self._conns)
        for c in conns:
            c.close()

    # ------------------------------------------------------------------ controller state
    def log(self, text: str) -> None:
        self.messages.append(text)

    def zero_ftsensor(self) -> None:
        with self.hub.lock:
            self.ft_offset = self._tcp_force_compensated()

    def set_watchdog(self, min_hz: float, t: float) -> None:
        with self.hub.lock:
            self.watchdog_hz = float(min_hz) if min_hz > 0 else 0.0
            self.watchdog_register = f"input_int_register_{self.script.off if self.script else 0}"
            self.watchdog_last_t = t

    def stop_program(self, why: str) -> None:
        """The running program ends: the robot decelerates, runtime state STOPPED (hub lock held)."""
        twin = self.hub.twin
        if self.script is not None and twin.robot.running:
            twin.speed_stop(self.program_stop_decel)
        self.script = None
        self.watchdog_hz = 0.0
        self.runtime_state = RuntimeState.STOPPED
        self.log(f"program stopped: {why}")

    def robot_mode(self) -> int:
        if not self.powered:
            return RobotMode.POWER_OFF
        return RobotMode.RUNNING if self.brakes_released else RobotMode.IDLE

    def safety_mode(self) -> int:
        return SafetyMode.PROTECTIVE_STOP if self.hub.twin.robot.mode == "protective_stop" else SafetyMode.NORMAL

    # ------------------------------------------------------------------ the per-cycle hook
    def _on_tick(self, t: float) -> None:
        twin = self.hub.twin
        pstop = twin.robot.mode == "protective_stop"
        if pstop and not self._was_pstop and self.script is not None:
            self.stop_program("protective stop")
        self._was_pstop = pstop
        if self.script is not None:
            if self.watchdog_hz > 0.0 and t - self.watchdog_last_t > 1.0 / self.watchdog_hz:
                self.watchdog_trips += 1
                self.watchdog_trip = (self.watchdog_last_t, t)
                self.stop_program(f"RTDE watchdog: no update of {self.watchdog_register} for "
                                  f"{t - self.watchdog_last_t:.3f} s (min frequency {self.watchdog_hz} Hz)")
            elif not self.script.cycle(t):
                self.stop_program("the script ended")
        values = self._snapshot(t)
        self.history.append((t, values["actual_TCP_pose"], values["actual_q"]))
        self.rtde.stream(t, values)

    def _tcp_force_compensated(self) -> np.ndarray:
        """Payload-compensated wrist wrench: force (base) and torque about the TCP (base), before the zero."""
        twin = self.hub.twin
        d, w = twin.data, twin.world
        R = d.site_xmat[w.site_wrist].reshape(3, 3)
        p_s = d.site_xpos[w.site_wrist]
        p_tcp = d.site_xpos[w.site_tcp]
        raw = np.asarray(twin.wrist.last_raw, dtype=float)
        f = R @ raw[:3]
        tau = R @ raw[3:]  # about the sensor origin
        # the payload's weight, as the sensor feels it (tool on sensor): force m·g (g = (0, 0, -9.81)),
        # moment c × m·g about the sensor origin
        f_pay = np.array([0.0, 0.0, -self.payload_kg * _G])
        c = R @ self.payload_cog_sensor
        f = f - f_pay
        tau = tau - np.cross(c, f_pay)
        # moment about the TCP point: tau_tcp = tau_s + (p_s - p_tcp) × f
        tau = tau + np.cross(p_s - p_tcp, f)
        return np.concatenate((f, tau))

    def _snapshot(self, t: float) -> dict[str, Any]:
        twin = self.hub.twin
        st = twin.robot_state()
        robot = twin.robot
        d, w = twin.data, twin.world
        pose = tuple(st.tcp_pose.tolist())
        q = tuple(d.qpos[:6].tolist())
        rmode, smode = self.robot_mode(), self.safety_mode()
        rbits = (_RS_POWER_ON if self.powered else 0) | (
            _RS_PROGRAM_RUNNING if self.runtime_state == RuntimeState.PLAYING else 0)
        sbits = _SS_PROTECTIVE_STOPPED if smode == SafetyMode.PROTECTIVE_STOP else _SS_NORMAL
        force = self._tcp_force_compensated() - self.ft_offset
        p_ref, R_ref = robot.ref_tcp()
        R_tcp = d.site_xmat[w.site_tcp].reshape(3, 3)
        acc = R_tcp.T @ np.array([0.0, 0.0, _G])  # a static accelerometer reads +g upward
        values: dict[str, Any] = {
            "timestamp": t,
            "actual_TCP_pose": pose,
            "actual_TCP_speed": tuple(st.tcp_twist.tolist()),
            "actual_q": q,
            "actual_qd": tuple(d.qvel[:6].tolist()),
            "target_q": tuple(robot.q_ref.tolist()),
            "target_qd": tuple(robot.qd_ref.tolist()),
            "target_TCP_pose": tuple(pose_from_site(p_ref, R_ref.reshape(-1)).tolist()),
            "target_TCP_speed": tuple(robot.v_cmd.tolist()),
            "actual_TCP_force": tuple(force.tolist()),
            "tcp_force_scalar": float(np.linalg.norm(force[:3])),
            "robot_mode": rmode,
            "safety_mode": smode,
            "safety_status": smode,
            "robot_status_bits": rbits,
            "safety_status_bits": sbits,
            "runtime_state": self.runtime_state,
            "joint_mode": (_JOINT_MODE_RUNNING,) * 6,
            "speed_scaling": 1.0,
            "target_speed_fraction": 1.0,
            "actual_tool_accelerometer": tuple(acc.tolist()),
            "payload": self.payload_kg,
            "payload_cog": tuple((w.flange_R_wrist @ self.payload_cog_sensor).tolist()),
            "tcp_offset": self.tcp_offset,
        }
        if self.generation == "e-series":
            values["ft_raw_wrench"] = tuple(np.asarray(twin.wrist.last_raw, dtype=float).tolist())
            values["tool_output_mode"] = self.tool_output_mode
            values["tool_digital_output0_mode"] = self.tool_digital_output_mode[0]
            values["tool_digital_output1_mode"] = self.tool_digital_output_mode[1]
        return values

    # ------------------------------------------------------------------ sockets
    def _accept_loop(self, lsock: socket.socket, kind: str) -> None:
        while not self._stop.is_set():
            try:
                sock, addr = lsock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(None)
            conn = Conn(sock, kind, f"{addr[0]}:{addr[1]}")
            with self._conns_lock:
                self._conns.add(conn)
            target = {"rtde": self.rtde.serve, "dashboard": self.dashboard.serve}.get(kind, self.script_server.serve)
            th = threading.Thread(target=self._serve, args=(target, conn), name=f"ur-{kind}-{conn.peer}",
                                  daemon=True)
            th.start()

    def _serve(self, target: Any, conn: Conn) -> None:
        try:
            target(conn)
        except OSError:
            pass
        finally:
            conn.close()
            with self._conns_lock:
                self._conns.discard(conn)


    # ------------------------------------------------------------------ inspection
    def pose_at(self, timestamp: float) -> tuple[float, ...] | None:
        """The TCP pose the emulator streamed with controller ``timestamp`` (None if no longer in the history)."""
        with self.hub.lock:
            for t, pose, _q in reversed(self.history):
                if abs(t - timestamp) < 1e-9:
                    return pose
        return None

    def stats(self) -> dict[str, Any]:
        with self.hub.lock:
            return {
                "sessions": len(self.rtde.sessions),
                "sent": sum(s.sent for s in self.rtde.sessions),
                "dropped": sum(s.dropped for s in self.rtde.sessions),
                "runtime_state": self.runtime_state,
                "program": self.program_name,
                "watchdog_hz": self.watchdog_hz,
                "watchdog_trips": self.watchdog_trips,
                "watchdog_trip": self.watchdog_trip,
                "commands_seen": dict(self.commands_seen),
                "out_int0": self.out_int[0],
                "in_int0": self.in_int[0],
                "messages": list(self.messages),
                "ft_offset": self.ft_offset.copy(),
                "scripts": len(self.scripts),
                "register_offset": None if self.script is None else self.script.off,
                "in_int": list(self.in_int),
                "out_int": list(self.out_int),
            }
