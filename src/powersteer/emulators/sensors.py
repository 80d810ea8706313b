"""Protocol-faithful sensor emulators backed by the twin (via a :class:`~powersteer.emulators.hub.TwinHub`).

Each emulator subscribes to one of the hub's sensor streams and sends every twin sample, as it arrives, in
the real wire format, so the sample rate on the wire is the twin's (wrist 100 Hz, probe 50 Hz by default):

* :class:`RobotiqTcpEmulator`: the Robotiq URCap's ASCII stream on TCP (63351) to every client, and the
  command port (63350), where ``SET ZRO`` zeroes the twin's wrist sensor;
* :class:`RobotiqSerialEmulator`: the sensor's Modbus RTU link on a pseudo-terminal: it answers function-3
  reads of its registers (wrench, accelerometer, firmware, serial number, production year) and the
  start-stream write (register 410 = 0x0200) with the echo, then streams 16-byte frames until a 0xFF jam;
* :class:`VarienseEmulator`: the FSE103 on a pseudo-terminal, ``layout="public"`` (20-byte) or ``"seed"``
  (18-byte) frames; ``z`` zeroes the twin's probe sensor, ``f``/``r`` select force/raw frames;
* :class:`LoadCellEmulator`: the Arduino printing the twin's load-cell ADC counts (including its saturated
  mode) on a pseudo-terminal.

Serial emulators publish a stable path (:attr:`path`, a link to the current ``/dev/pts/N``) for the driver.

Fault hooks (every emulator; each applies at the next frame, from the streaming thread, so frames are never
interleaved): :meth:`inject_garbage` (bytes that cannot start a frame of that protocol, so the decoder
counts are exact), :meth:`inject_truncated` (the next frame cut to its first half), :meth:`inject_bad_crc`
(RTU only: the next frame with a wrong CRC), :meth:`set_nan` (values become NaN where the wire can carry one),
:meth:`mute` (no frames: a dropout, the link stays up), :meth:`freeze` (the last value repeated),
:meth:`disconnect` (TCP: close the clients' sockets; serial: hang up the terminal and make a new one at the
same path). :attr:`history` keeps what was sent, for tests.
"""

from __future__ import annotations

import ipaddress
import math
import queue
import random
import select
import socket
import threading
from collections import deque
from typing import Any, ClassVar, NamedTuple

from powersteer.emulators.hub import TwinHub
from powersteer.emulators.pty import PtyPort
from powersteer.protocols import loadcell as lcp
from powersteer.protocols import robotiq as rq
from powersteer.protocols import variense as vp

__all__ = [
    "Sent",
    "SensorEmulator",
    "RobotiqTcpEmulator",
    "RobotiqSerialEmulator",
    "VarienseEmulator",
    "LoadCellEmulator",
]

_HISTORY = 8192  # frames kept in ``history`` (bookkeeping for tests, not a device parameter)
_RX_PAUSE_S = 0.1  # a serial emulator's longest wait for the driver's bytes; a pause this long ends a frame


class Sent(NamedTuple):
    """One frame the emulator sent: the twin sample's time (sim s), the values on the wire, and whether the
    frame went out whole and valid (``False`` for a truncated or bad-CRC frame)."""

    t: float
    values: tuple
    intact: bool


class SensorEmulator:
    """The shared part: the hub subscription, the streaming thread, the fault state and the history."""

    sensor: ClassVar[str] = ""
    name: ClassVar[str] = "sensor"
    _garbage_exclude: ClassVar[frozenset[int]] = frozenset()

    def __init__(self, hub: TwinHub, seed: int = 0) -> None:
        if not isinstance(hub, TwinHub):
            raise ValueError(f"{self.name} emulator needs a TwinHub, got {type(hub).__name__}")
        self.hub = hub
        self._rng = random.Random(seed)
        self._fault_lock = threading.Lock()
        self._pending: list[bytes] = []
        self._nan = False
        self._muted = False
        self._frozen = False
        self._truncate_next = False
        self._bad_crc_next = False
        self._last_values: tuple | None = None
        self.history: deque[Sent] = deque(maxlen=_HISTORY)
        self.frames_sent = 0
        self._q: queue.SimpleQueue | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    # ------------------------------------------------------------------ life cycle
    def start(self) -> SensorEmulator:
        """Open the transport and start streaming (idempotent)."""
        if self._threads:
            return self
        self._stop.clear()
        self._open_transport()
        self._q = self.hub.subscribe(self.sensor)
        self._spawn(self._stream_loop, "stream")
        self._start_threads()
        return self

    def stop(self) -> None:
        """Stop streaming and close the transport; :meth:`start` brings it back at the same address."""
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        self._threads = []
        if self._q is not None:
            self.hub.unsubscribe(self.sensor, self._q)
            self._q = None
        self._close_transport()

    def close(self) -> None:
        """Stop for good (also removes temporary files)."""
        self.stop()

    def __enter__(self) -> SensorEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _spawn(self, fn: Any, what: str) -> None:
        th = threading.Thread(target=fn, name=f"emu-{self.name}-{what}", daemon=True)
        self._threads.append(th)
        th.start()

    # ------------------------------------------------------------------ fault hooks
    def inject_garbage(self, nbytes: int) -> bytes:
        """Send ``nbytes`` random bytes before the next frame (none can start a frame). Returns them."""
        if isinstance(nbytes, bool) or not isinstance(nbytes, int) or nbytes < 1:
            raise ValueError(f"inject_garbage: nbytes must be a positive integer, got {nbytes!r}")
        allowed = [b for b in range(256) if b not in self._garbage_exclude]
        data = bytes(self._rng.choice(allowed) for _ in range(nbytes))
        with self._fault_lock:
            self._pending.append(data)
        return data

    def inject_truncated(self) -> None:
        """Cut the next frame to its first half."""
        with self._fault_lock:
            self._truncate_next = True

    def inject_bad_crc(self) -> None:
        raise ValueError(f"{self.name}: this protocol has no CRC; use inject_truncated() or inject_garbage()")

    def set_nan(self, on: bool) -> None:
        """While on, every value sent is NaN."""
        with self._fault_lock:
            self._nan = bool(on)

    def mute(self, on: bool) -> None:
        """While on, no frames are sent (a dropout; the link stays up)."""
        with self._fault_lock:
            self._muted = bool(on)

    def freeze(self, on: bool) -> None:
        """While on, the last value is sent again and again (a stuck sensor; frames keep coming)."""
        with self._fault_lock:
            self._frozen = bool(on)

    def disconnect(self) -> None:  # pragma: no cover - per transport
        raise NotImplementedError

    # ------------------------------------------------------------------ streaming
    def _stream_loop(self) -> None:
        q = self._q
        assert q is not None
        while not self._stop.is_set():
            try:
                sample = q.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                self._emit(sample)
            except Exception:  # noqa: BLE001 - an emulator thread must keep streaming
                if self._stop.is_set():
                    return

    def _emit(self, sample: Any) -> None:
        values = self._values(sample)
        trunc = bad = False
        with self._fault_lock:
            pending, self._pending = self._pending, []
            muted = self._muted
            ready = self._ready()
            if not muted and ready:  # a "next frame" fault waits for a frame that is really sent
                if self._frozen and self._last_values is not None:
                    values = self._last_values
                else:
                    self._last_values = values
                if self._nan:
                    values = tuple(math.nan for _ in values)
                trunc, self._truncate_next = self._truncate_next, False
                bad, self._bad_crc_next = self._bad_crc_next, False
        out = b"".join(pending)
        if not muted and ready:
            frame = self._encode(values, sample, bad)
            if trunc:
                frame = frame[: len(frame) // 2]
            out += frame
            self.history.append(Sent(float(sample.t), values, not (trunc or bad)))
            self.frames_sent += 1
        if out:
            self._send(out)

    def _ready(self) -> bool:
        return True

    # per protocol
    def _values(self, sample: Any) -> tuple:  # pragma: no cover - abstract
        raise NotImplementedError

    def _encode(self, values: tuple, sample: Any, bad_crc: bool) -> bytes:  # pragma: no cover - abstract
        raise NotImplementedError

    # per transport
    def _open_transport(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _close_transport(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _start_threads(self) -> None:
        pass

    def _send(self, data: bytes) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


# --------------------------------------------------------------------------------------------
# Robotiq through the UR controller: TCP
# --------------------------------------------------------------------------------------------
def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class RobotiqTcpEmulator(SensorEmulator):
    """The Robotiq URCap's ports: the ASCII stream (``port``) and the command port (``cmd_port``).

    Port 0 picks a free port; the bound ports are :attr:`port` and :attr:`cmd_port` (kept across
    :meth:`stop` / :meth:`start`, so a restarted emulator listens where the driver expects it). Frames are
    ``"( %.2f , %.2f , %.2f , %.3f , %.3f , %.3f )"`` followed by ``terminator`` (none by default: no
    terminator is confirmed). A host that is not a loopback address is refused unless ``allow_remote=True``.
    The command port accepts ``SET ZRO`` (any number of commands per connection, no reply: the URCap's own
    script sends and closes) and zeroes the twin's wrist sensor.
    """

    sensor = "wrist"
    name = "robotiq-tcp"
    _garbage_exclude = frozenset(b"( \t\r\n")  # no frame start, no separator whitespace

    def __init__(
        self,
        hub: TwinHub,
        host: str = "127.0.0.1",
        port: int = 63351,
        cmd_port: int = 63350,
        *,
        allow_remote: bool = False,
        terminator: bytes = b"",
        seed: int = 0,
    ) -> None:
        super().__init__(hub, seed)
        if not allow_remote and not _is_loopback(host):
            raise ValueError(
                f"robotiq-tcp emulator: refusing to listen on {host!r}, which is not a loopback address; "
                "pass allow_remote=True to expose the emulator on the network"
            )
        for what, p in (("port", port), ("cmd_port", cmd_port)):
            if isinstance(p, bool) or not isinstance(p, int) or not 0 <= p <= 65535:
                raise ValueError(
                    f"robotiq-tcp emulator: {what} must be 0 (any free port) or 1..65535, got {p!r}"
                )
        self.host = host
        self.port = port
        self.cmd_port = cmd_port
        self.terminator = bytes(terminator)
        self.zero_commands = 0
        self.commands: list[bytes] = []
        self._listen: list[socket.socket] = []
        self._clients: list[socket.socket] = []
        self._cmd_clients: dict[socket.socket, bytearray] = {}
        self._clients_lock = threading.Lock()

    @property
    def clients(self) -> int:
        """Stream clients connected now."""
        with self._clients_lock:
            return len(self._clients)

    def _bind(self, port: int) -> socket.socket:
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        s = socket.socket(family, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((self.host, port))
        except OSError as exc:
            s.close()
            raise OSError(f"robotiq-tcp emulator: cannot listen on {self.host}:{port} ({exc}); use port 0 "
                          "for any free port") from None
        s.listen(8)
        return s

    def _open_transport(self) -> None:
        stream = self._bind(self.port)
        try:
            cmd = self._bind(self.cmd_port)
        except OSError:
            stream.close()
            raise
        self.port = stream.getsockname()[1]
        self.cmd_port = cmd.getsockname()[1]
        self._listen = [stream, cmd]

    def _start_threads(self) -> None:
        self._spawn(self._net_loop, "net")

    def _close_transport(self) -> None:
        for s in self._listen:
            s.close()
        self._listen = []
        self.disconnect()

    def disconnect(self) -> None:
        """Close every client connection (stream and command); the ports keep listening."""
        with self._clients_lock:
            socks = self._clients + list(self._cmd_clients)
            self._clients = []
            self._cmd_clients = {}
        for c in socks:
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            c.close()

    def _net_loop(self) -> None:
        stream_l, cmd_l = self._listen
        while not self._stop.is_set():
            with self._clients_lock:
                watch = [stream_l, cmd_l, *self._clients, *self._cmd_clients]
            try:
                ready, _, _ = select.select(watch, [], [], 0.1)
            except (OSError, ValueError):
                continue  # a socket closed under us (disconnect); rebuild the list
            for s in ready:
                if s is stream_l or s is cmd_l:
                    try:
                        conn, _ = s.accept()
                    except OSError:
                        continue
                    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    with self._clients_lock:
                        if s is stream_l:
                            conn.settimeout(0.5)
                            self._clients.append(conn)
                        else:
                            self._cmd_clients[conn] = bytearray()
                    continue
                try:
                    data = s.recv(4096)
                except OSError:
                    data = b""
                with self._clients_lock:
                    if s in self._cmd_clients:
                        if data:
                            self._cmd_clients[s] += data
                            self._handle_commands(self._cmd_clients[s])
                            continue
                        self._cmd_clients.pop(s, None)
                    elif data:
                        continue  # the stream port ignores what clients send
                    elif s in self._clients:
                        self._clients.remove(s)
                s.close()

    def _handle_commands(self, buf: bytearray) -> None:
        cmd = rq.SET_ZERO_COMMAND
        while True:
            i = buf.find(cmd)
            if i < 0:
                # keep a possible partial command at the end
                keep = max(len(buf) - (len(cmd) - 1), 0)
                if keep:
                    self.commands.append(bytes(buf[:keep]))
                del buf[:keep]
                return
            if i:
                self.commands.append(bytes(buf[:i]))
            self.commands.append(cmd)
            del buf[: i + len(cmd)]
            self.hub.call(self.hub.twin.zero_wrist_sensor)
            self.zero_commands += 1

    def _values(self, sample: Any) -> tuple:
        return tuple(float(v) for v in sample.wrench_sensor)

    def _encode(self, values: tuple, sample: Any, bad_crc: bool) -> bytes:
        return rq.encode_ascii_frame(values, self.terminator, allow_nan=True)

    def _send(self, data: bytes) -> None:
        with self._clients_lock:
            clients = list(self._clients)
        dead = []
        for c in clients:
            try:
                c.sendall(data)
            except OSError:
                dead.append(c)
        if dead:
            with self._clients_lock:
                for c in dead:
                    if c in self._clients:
                        self._clients.remove(c)
            for c in dead:
                c.close()


# --------------------------------------------------------------------------------------------
# Serial devices on a pseudo-terminal
# --------------------------------------------------------------------------------------------
class _PtyEmulator(SensorEmulator):
    """A serial-device emulator: a :class:`PtyPort` and a thread reading what the driver writes."""

    def __init__(self, hub: TwinHub, link_path: str | None = None, seed: int = 0) -> None:
        super().__init__(hub, seed)
        self.port = PtyPort(self.name, link_path)
        self.received = bytearray()  # everything the driver wrote (bookkeeping for tests)

    @property
    def path(self) -> str:
        """The device path a driver opens (stable across :meth:`disconnect`, :meth:`stop`, :meth:`start`)."""
        return self.port.path

    def _open_transport(self) -> None:
        self.port.open()

    def _close_transport(self) -> None:
        self.port.hangup()

    def close(self) -> None:
        self.stop()
        self.port.close()

    def _start_threads(self) -> None:
        self._spawn(self._rx_loop, "rx")

    def disconnect(self) -> None:
        """Hang up the terminal (the driver's reads fail) and open a new one at the same path."""
        self.port.hangup()
        self._on_hangup()
        if not self._stop.is_set():
            self.port.open()

    def _on_hangup(self) -> None:
        pass

    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            data = self.port.read(_RX_PAUSE_S)
            try:
                if data:
                    self.received += data
                    self._on_bytes(data)
                else:
                    self._on_silence()
            except Exception:  # noqa: BLE001 - keep serving
                pass

    def _on_bytes(self, data: bytes) -> None:
        pass

    def _on_silence(self) -> None:
        """Nothing arrived for ``_RX_PAUSE_S``."""

    def _send(self, data: bytes) -> None:
        self.port.write(data)


class RobotiqSerialEmulator(_PtyEmulator):
    """The FT-150/300 on RS-485/USB (Modbus RTU, slave ``slave_id``; protocols.md §2.2).

    **Modbus mode** (at power-up and after a stream stop). The emulator frames requests as a slave does:
    a frame of a standard function (1-6: 8 bytes; 15, 16: 9 + byte count) is checked by its CRC; a bad CRC
    or a frame for another slave id (or the broadcast id 0) gets no answer at all. When a partial frame
    meets a pause of ``_RX_PAUSE_S`` (0.1 s: the RTU inter-frame silence, generously), its first byte is
    dropped and the scan resumes, so a frame cut short on the line cannot hide the next one. For this slave:

    * function 3 (read holding registers) answers the registers below; exception 3 (illegal data value) for
      a count of 0 or above 125, exception 2 (illegal data address) when any register of the range is not
      one of them;
    * function 16 (write multiple registers) is echoed; writing 0x0200 to register 410 starts the stream;
      other writes change nothing;
    * the other standard functions get exception 1 (illegal function).

    Registers: 180-185 the wrench of the twin's newest wrist sample in the stream's counts (Fx, Fy, Fz in
    1/100 N, Mx, My, Mz in 1/1000 N·m; values beyond int16 clipped, as a saturated sensor reports them);
    190-192 the accelerometer in 1/1000 g: the specific force at the sensor in the sensor frame, quasi-static
    (gravity only: the arm's own acceleration is left out; the axes are assumed to be the sensor's);
    500-502 the firmware version, 510-513 the serial number and 514 the production year, encoded as
    ros-industrial/robotiq ``rq_sensor_com.cpp`` decodes them (defaults: ``devices.robotiq_emulator_*``).
    ``identity_registers=False`` plays a sensor without 500-514 (they answer exception 2).

    **Stream mode** (after the start write's echo): 16-byte frames at the twin's wrist rate; no Modbus
    request is answered. Any 0xFF byte stops the stream (the manual sends about 50 over 0.5 s; how many the
    sensor needs is not documented, so one is enough here) and the sensor is back in Modbus mode.
    ``set_nan`` is refused: int16 counts cannot carry a NaN. Fault hooks (mute, freeze, ...) act on the
    stream only; registers 180-185 always read the newest sample.
    """

    sensor = "wrist"
    name = "robotiq-serial"
    _garbage_exclude = frozenset(rq.STREAM_HEADER[:1])

    def __init__(self, hub: TwinHub, slave_id: int = rq.MODBUS_SLAVE_ID, link_path: str | None = None,
                 seed: int = 0, *, serial_number: str | None = None, production_year: int | None = None,
                 firmware_version: str | None = None, identity_registers: bool = True) -> None:
        super().__init__(hub, link_path, seed)
        dc = hub.twin.cfg.devices
        serial_number = dc.robotiq_emulator_serial_number if serial_number is None else serial_number
        production_year = dc.robotiq_emulator_production_year if production_year is None else production_year
        firmware_version = dc.robotiq_emulator_firmware_version if firmware_version is None else firmware_version
        if isinstance(production_year, bool) or not isinstance(production_year, int) \
                or not 0 <= production_year <= 0xFFFF:
            raise ValueError(f"robotiq-serial emulator: production_year must be 0..65535 (one register), "
                             f"got {production_year!r}")
        try:
            identity = (
                dict(enumerate(rq.encode_firmware_version(firmware_version), rq.FIRMWARE_REGISTER))
                | dict(enumerate(rq.encode_serial_number(serial_number), rq.SERIAL_NUMBER_REGISTER))
                | {rq.PRODUCTION_YEAR_REGISTER: production_year}
            )
        except ValueError as exc:
            raise ValueError(f"robotiq-serial emulator: {exc}") from None
        self._identity: dict[int, int] = identity if identity_registers else {}
        self.serial_number = serial_number
        self.production_year = production_year
        self.firmware_version = firmware_version
        self.slave_id = slave_id
        self.streaming = False
        self.start_requests = 0
        self.jams = 0
        self.reads_answered = 0
        self.exceptions_sent = 0
        self._rx = bytearray()
        self._newest: tuple | None = None  # the newest sample's (clipped) wrench, for registers 180-185

    def _ready(self) -> bool:
        return self.streaming

    def _on_hangup(self) -> None:
        self.streaming = False
        self._rx.clear()

    def _on_bytes(self, data: bytes) -> None:
        self._parse(data, silence=False)

    def _on_silence(self) -> None:
        self._parse(b"", silence=True)

    def _parse(self, data: bytes, silence: bool) -> None:
        buf = self._rx
        buf += data
        while buf:
            if buf[0] == rq.JAM_BYTE:
                if self.streaming:
                    self.jams += 1
                self.streaming = False
                del buf[0]
                continue
            if self.streaming:  # in stream mode only the 0xFF train is heard
                del buf[0]
                continue
            size = rq.request_size(buf)
            if size == 0 or (size is not None and len(buf) >= size and not rq.check_crc(bytes(buf[:size]))):
                del buf[0]  # no frame starts here: resynchronise on the next byte
                continue
            if size is None or len(buf) < size:
                if silence:  # the frame was cut short on the line: it ends at the pause
                    del buf[0]
                    continue
                return
            frame = bytes(buf[:size])
            del buf[:size]
            if frame[0] == self.slave_id:
                self._serve(frame)

    def _serve(self, frame: bytes) -> None:
        sid, fc = frame[0], frame[1]
        if fc == 0x03:
            _, start, count = rq.decode_read_holding_registers_request(frame)
            if not 1 <= count <= rq.MAX_READ_REGISTERS:
                self._exception(fc, rq.ILLEGAL_DATA_VALUE)
                return
            regs = self._registers(start, count)
            if regs is None:
                self._exception(fc, rq.ILLEGAL_DATA_ADDRESS)
                return
            self.reads_answered += 1  # counted first: a client that has the reply sees the count
            self.port.write(rq.encode_read_holding_registers_reply(sid, regs))
        elif fc == 0x10:
            start = int.from_bytes(frame[2:4], "big")
            count = int.from_bytes(frame[4:6], "big")
            value = int.from_bytes(frame[7:9], "big")
            echo = rq.encode_write_registers_reply(sid, start, count)
            if start == rq.STREAM_START_REGISTER and count == 1 and value == rq.STREAM_START_VALUE:
                # under the stream thread's lock: no frame can go out before the echo, and a client that
                # has the echo sees the stream mode
                with self._fault_lock:
                    self.start_requests += 1
                    self.streaming = True
                    self.port.write(echo)
            else:
                self.port.write(echo)
        else:
            self._exception(fc, rq.ILLEGAL_FUNCTION)

    def _exception(self, fc: int, code: int) -> None:
        self.exceptions_sent += 1
        self.port.write(rq.encode_exception_reply(self.slave_id, fc, code))

    def _registers(self, start: int, count: int) -> list[int] | None:
        """The register values of ``start .. start + count - 1``; ``None`` if any of them does not exist."""
        addrs = range(start, start + count)
        table: dict[int, int] = dict(self._identity)
        w0, a0 = rq.WRENCH_REGISTER, rq.ACCELEROMETER_REGISTER
        if any(w0 <= a < w0 + 6 for a in addrs):
            table |= dict(enumerate(self._wrench_counts(), w0))
        if any(a0 <= a < a0 + 3 for a in addrs):
            table |= dict(enumerate(self._accel_counts(), a0))
        if not all(a in table for a in addrs):
            return None
        return [table[a] for a in addrs]

    def _wrench_counts(self) -> tuple[int, ...]:
        w = self._newest
        return (0,) * 6 if w is None else rq.wrench_counts(w)

    def _accel_counts(self) -> tuple[int, ...]:
        tw = self.hub.twin

        def specific_force_sensor():
            R = tw.data.site_xmat[tw.world.site_wrist].reshape(3, 3)
            return R.T @ -tw.model.opt.gravity  # at rest an accelerometer reads +1 g upwards

        f = self.hub.call(specific_force_sensor)
        lim = 32767
        return tuple(max(-lim - 1, min(lim, round(float(v) / rq.STANDARD_GRAVITY * rq.ACCEL_SCALE))) for v in f)

    def set_nan(self, on: bool) -> None:
        raise ValueError(
            "robotiq-serial: the RTU stream carries int16 counts, which have no NaN; use inject_bad_crc(), "
            "inject_truncated() or inject_garbage() instead"
        )

    def inject_bad_crc(self) -> None:
        """Send the next frame with a wrong CRC."""
        with self._fault_lock:
            self._bad_crc_next = True

    def _values(self, sample: Any) -> tuple:
        w = [float(v) for v in sample.wrench_sensor]
        lim_f, lim_t = 32767 / rq.FORCE_SCALE, 32767 / rq.TORQUE_SCALE
        lo_f, lo_t = -32768 / rq.FORCE_SCALE, -32768 / rq.TORQUE_SCALE
        v = tuple(min(max(v, lo_f), lim_f) for v in w[:3]) + tuple(min(max(v, lo_t), lim_t) for v in w[3:])
        self._newest = v
        return v

    def _encode(self, values: tuple, sample: Any, bad_crc: bool) -> bytes:
        frame = rq.encode_rtu_frame(values)
        if bad_crc:
            frame = frame[:-1] + bytes([frame[-1] ^ 0x01])
        return frame


class VarienseEmulator(_PtyEmulator):
    """The FSE103: frames of ``layout`` ("public" 20-byte or "seed" 18-byte) carrying the twin's probe force.

    The timestamp is the twin sample's time in milliseconds (mod 2^32; its real unit is unconfirmed). ``z``
    zeroes the twin's probe sensor; ``f`` / ``r`` select force / raw frames. The twin has no raw-count model,
    so raw frames (type ``'r'``, public layout only) carry the same numbers.
    """

    sensor = "probe"
    name = "variense"
    _garbage_exclude = frozenset((vp.PUBLIC_START, vp.SEED_START))

    def __init__(
        self, hub: TwinHub, layout: str = "public", link_path: str | None = None, seed: int = 0
    ) -> None:
        if layout not in ("public", "seed"):
            raise ValueError(f"variense emulator: layout must be 'public' or 'seed', got {layout!r}")
        super().__init__(hub, link_path, seed)
        self.layout = layout
        self.kind = "f"
        self.commands: list[str] = []

    def _on_bytes(self, data: bytes) -> None:
        for cmd in vp.parse_commands(data):
            self.commands.append(cmd)
            if cmd == "zero":
                self.hub.call(self.hub.twin.zero_probe_sensor)
            elif cmd == "force":
                self.kind = "f"
            elif cmd == "raw":
                self.kind = "r"

    def _values(self, sample: Any) -> tuple:
        return tuple(float(v) for v in sample.force_sensor)

    def _encode(self, values: tuple, sample: Any, bad_crc: bool) -> bytes:
        ts = int(round(sample.t * 1000.0)) & 0xFFFFFFFF
        kind = self.kind if self.layout == "public" else "f"
        return vp.encode_frame(values, ts, kind, self.layout, allow_nan=True)  # type: ignore[arg-type]


class LoadCellEmulator(_PtyEmulator):
    """The Arduino printing the twin's load-cell ADC counts, one ``"%d\\r\\n"`` line per sample.

    ``set_nan`` prints ``nan`` lines (what Arduino's ``Serial.println`` prints for a float NaN). A truncated
    line is detected only when it joins the next line into an invalid number (true for counts >= 100, which
    the load cell's 2.5 V / 4.2 V rest levels give); a line protocol has no other check.
    """

    sensor = "loadcell"
    name = "loadcell"
    _garbage_exclude = frozenset(b"0123456789nNaA \t\r\n")

    def _values(self, sample: Any) -> tuple:
        return (int(sample.counts),)

    def _encode(self, values: tuple, sample: Any, bad_crc: bool) -> bytes:
        c = values[0]
        if isinstance(c, float) and math.isnan(c):
            return b"nan\r\n"
        top = 2 ** self.hub.twin.cfg.twin.loadcell.adc_bits - 1
        return lcp.encode_line(int(c), max_count=top)
