"""Robotiq FT-150 / FT-300 wrist sensor: readers for the two links (protocols.md §2).

* :class:`RobotiqTcpReader` reads the ASCII stream the Robotiq URCap serves on the UR controller (TCP 63351)
  and zeroes through its command port (``SET ZRO`` on TCP 63350).
* :class:`RobotiqSerialReader` talks to the sensor directly on RS-485/USB: it stops any running stream with
  the 0xFF jam, reads the sensor's serial number, production year and firmware version (Modbus RTU function
  3, slave 9; once, on the first connection), writes 0x0200 to holding register 410 (function 16), checks the
  echo and decodes the 16-byte stream frames; it sends the jam again when it closes.

Both expose :attr:`device_info` (``serial_number``, ``production_year``, ``firmware_version``, each ``None``
when not known, and ``unavailable``: why, per missing item) and :meth:`device_info_text` for messages.

Both publish :class:`~powersteer.core.types.WrenchSample` ``[Fx, Fy, Fz, Mx, My, Mz]`` in N and N·m in the
sensor frame, stamped on arrival with ``time.monotonic()``.
"""

from __future__ import annotations

import logging
import socket
import time

import numpy as np

from powersteer.core.types import WrenchSample
from powersteer.devices.errors import DeviceError
from powersteer.devices.params import DevicesParams
from powersteer.devices.reader import SensorReader, SerialReader
from powersteer.protocols import robotiq as rq

log = logging.getLogger("powersteer.devices")

__all__ = ["RobotiqTcpReader", "RobotiqSerialReader", "describe_device_info"]

_INFO_ITEMS = (("serial_number", "serial number"), ("production_year", "production year"),
               ("firmware_version", "firmware"))


def _no_info(reason: str) -> dict:
    return {key: None for key, _ in _INFO_ITEMS} | {"unavailable": {key: reason for key, _ in _INFO_ITEMS}}


def describe_device_info(info: dict | None) -> str:
    """One line for the operator: ``serial number EMU-0001, production year 2020, firmware FTS-3.0.2``, with
    ``serial number: unavailable (reason)`` for an item the sensor did not give."""
    if info is None:
        return "serial number: unavailable (not read yet: the sensor has not connected)"
    missing = info.get("unavailable", {})
    reasons = {missing.get(key) for key, _ in _INFO_ITEMS}
    if len(reasons) == 1 and None not in reasons:  # nothing read, for one reason: say it once
        return f"serial number: unavailable ({reasons.pop()})"
    parts = []
    for key, label in _INFO_ITEMS:
        v = info.get(key)
        parts.append(f"{label} {v}" if v is not None else f"{label}: unavailable ({missing.get(key, 'not read')})")
    return ", ".join(parts)


def _check_port(port: int, what: str) -> int:
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise ValueError(f"robotiq-tcp: {what} must be a TCP port number in 1..65535, got {port!r}")
    return port


def _wrench_sample(t: float, seq: int, wrench) -> WrenchSample:  # noqa: ANN001
    return WrenchSample(t=t, seq=seq, wrench_sensor=np.array(wrench, dtype=float))


class RobotiqTcpReader(SensorReader[WrenchSample]):
    """The Robotiq ASCII stream through the UR controller.

    ``host``: the robot's address; ``port``: the stream (default 63351); ``cmd_port``: the URCap's command
    port (default 63350), used by :meth:`zero`. A ``nan`` component (what a C ``printf`` writes; what the
    URCap really sends is unconfirmed) is delivered as NaN rather than dropped.
    """

    kind = "robotiq-tcp"
    hint = "is the robot reachable, and the Robotiq FT URCap installed with the sensor connected?"

    def __init__(
        self,
        host: str,
        port: int = 63351,
        cmd_port: int = 63350,
        *,
        devices: DevicesParams | None = None,
    ) -> None:
        if not isinstance(host, str) or not host:
            raise ValueError(f"robotiq-tcp: host must be the robot's address, got {host!r}")
        self.host = host
        self.port = _check_port(port, "port")
        self.cmd_port = _check_port(cmd_port, "cmd_port")
        super().__init__(f"{host}:{port}", devices)
        self._sock: socket.socket | None = None

    @property
    def device_info(self) -> dict:
        """Nothing to read: the URCap's stream carries only the wrench (see :class:`RobotiqSerialReader`)."""
        return _no_info("the Robotiq URCap's TCP stream carries no identity registers")

    def device_info_text(self) -> str:
        return describe_device_info(self.device_info)

    def _make_decoder(self) -> rq.AsciiStreamDecoder:
        return rq.AsciiStreamDecoder(allow_nan=True)

    def _open(self) -> bytes | None:
        sock = socket.create_connection((self.host, self.port), timeout=self.cfg.reader_connect_timeout_s)
        sock.settimeout(self.cfg.reader_read_timeout_s)
        self._sock = sock
        return None

    def _read(self) -> bytes:
        assert self._sock is not None
        try:
            data = self._sock.recv(65536)
        except TimeoutError:
            return b""
        if not data:
            raise ConnectionError("the controller closed the connection")
        return data

    def _close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()

    def _sample(self, t: float, seq: int, frame: rq.AsciiFrame) -> WrenchSample:
        return _wrench_sample(t, seq, frame.wrench)

    def _is_nan(self, sample: WrenchSample) -> bool:
        return bool(np.isnan(sample.wrench_sensor).any())

    def zero(self, timeout_s: float | None = None) -> None:
        """Send ``SET ZRO`` to the URCap's command port (its driver then subtracts the current reading).

        Raises DeviceError when the port cannot be reached. Remote access to 63350 is unconfirmed (the URCap
        itself connects from 127.0.0.1); the message says what to do instead.
        """
        if timeout_s is None:
            timeout_s = self.cfg.reader_connect_timeout_s
        try:
            with socket.create_connection((self.host, self.cmd_port), timeout=timeout_s) as s:
                s.sendall(rq.SET_ZERO_COMMAND)
        except OSError as exc:
            raise DeviceError(
                f"robotiq-tcp: cannot send SET ZRO to {self.host}:{self.cmd_port} ({exc}); the URCap may "
                "accept commands only from the robot itself: run rq_set_zero() in a URScript program "
                "instead, or zero in software (the bias estimator)"
            ) from None


class RobotiqSerialReader(SerialReader[WrenchSample]):
    """The sensor on RS-485/USB: Modbus RTU start-stream write, then the 16-byte stream (protocols.md §2.2).

    On every open: the 0xFF jam (``devices.robotiq_jam_bytes`` bytes) stops a stream left running, then after
    ``devices.robotiq_jam_settle_s`` the input is flushed and 0x0200 is written to register 410 of slave
    ``devices.robotiq_slave_id``; the echo must arrive within ``devices.robotiq_echo_timeout_s``. On close the
    jam is sent again.

    On the first open that gets that far, before the start write, the reader reads (function 3) the serial
    number (registers 510-513), the production year (514) and the firmware version (500-502), as
    ros-industrial/robotiq's driver does, each reply awaited ``devices.robotiq_info_timeout_s``: the result is
    :attr:`device_info` (logged once). A sensor that does not answer (no reply: the remaining reads are
    skipped) or answers with a Modbus exception still streams; the missing items say why in
    ``device_info["unavailable"]``.

    :meth:`zero` is a **software** zero: the manual extract and the ROS driver give no zero register (the ROS
    driver's zero copies the current reading into an offset), so the reader does the same: the next frame's
    counts become the offset subtracted from every later frame (:attr:`zero_offset`, :meth:`clear_zero`).
    """

    kind = "robotiq-serial"

    def __init__(
        self,
        device: str,
        baud: int = 19200,
        *,
        slave_id: int | None = None,
        devices: DevicesParams | None = None,
    ) -> None:
        super().__init__(device, baud, devices)
        sid = self.cfg.robotiq_slave_id if slave_id is None else slave_id
        if isinstance(sid, bool) or not isinstance(sid, int) or not 1 <= sid <= 247:
            raise ValueError(
                f"robotiq-serial: the Modbus slave id must be 1..247 (the sensor's is 9), got {sid!r}"
            )
        self.slave_id = sid
        self._offset: tuple[int, ...] = (0,) * 6
        self._zero_wanted = False
        self._device_info: dict | None = None

    @property
    def hint(self) -> str:  # type: ignore[override]
        return (f"is the sensor powered and wired to this port (RS-485/USB adapter), at {self.baud} baud "
                f"8N1, Modbus slave {self.slave_id}?")

    def _make_decoder(self) -> rq.RtuStreamDecoder:
        return rq.RtuStreamDecoder()

    def _open(self) -> bytes | None:
        self._open_port()
        ser = self._ser
        cfg = self.cfg
        self._write(rq.jam_signal(cfg.robotiq_jam_bytes))
        if cfg.robotiq_jam_settle_s > 0:
            time.sleep(cfg.robotiq_jam_settle_s)
        ser.reset_input_buffer()
        if self._device_info is None:
            self._device_info = self._read_device_info()
            log.info("%s on %s: %s", self.kind, self.device, describe_device_info(self._device_info))
        self._write(rq.start_stream_request(self.slave_id))
        expected = rq.start_stream_reply(self.slave_id)
        exc_head = bytes([self.slave_id, 0x90])
        buf = bytearray()
        deadline = time.monotonic() + cfg.robotiq_echo_timeout_s
        while True:
            i = buf.find(expected)
            if i >= 0:
                dec = self._decoder
                assert dec is not None
                dec.bytes_discarded += i  # whatever preceded the echo
                return bytes(buf[i + len(expected) :])
            k = buf.find(exc_head)
            if k >= 0 and len(buf) >= k + 5 and rq.check_crc(bytes(buf[k : k + 5])):
                raise DeviceError(
                    f"robotiq-serial: the sensor on {self.device} refused the start-stream write (Modbus "
                    f"exception code {buf[k + 2]}); is slave {self.slave_id} a Robotiq FT-150/300?"
                )
            if time.monotonic() >= deadline:
                got = bytes(buf[:16]).hex(" ")
                raise DeviceError(
                    f"robotiq-serial: no echo of the start-stream write (slave {self.slave_id}, register "
                    f"{rq.STREAM_START_REGISTER} = 0x{rq.STREAM_START_VALUE:04X}) in "
                    f"{cfg.robotiq_echo_timeout_s:.1f} s on {self.device} "
                    f"(got {len(buf)} bytes{': ' + got if buf else ''}); {self.hint}"
                )
            buf += ser.read(max(ser.in_waiting, 1))

    @property
    def device_info(self) -> dict | None:
        """What the sensor said about itself at the first connection (see the class docstring); ``None``
        before that connection."""
        info = self._device_info
        return None if info is None else info | {"unavailable": dict(info["unavailable"])}

    def device_info_text(self) -> str:
        return describe_device_info(self._device_info)

    def _read_device_info(self) -> dict:
        """Function-3 reads of the identity registers (in the reader thread, the stream stopped)."""
        info: dict = {key: None for key, _ in _INFO_ITEMS} | {"unavailable": {}}
        reads = (
            ("serial_number", rq.SERIAL_NUMBER_REGISTER, rq.SERIAL_NUMBER_REGISTERS, rq.decode_serial_number),
            ("production_year", rq.PRODUCTION_YEAR_REGISTER, 1, lambda regs: int(regs[0])),
            ("firmware_version", rq.FIRMWARE_REGISTER, rq.FIRMWARE_REGISTERS, rq.decode_firmware_version),
        )
        for i, (key, start, count, decode) in enumerate(reads):
            try:
                info[key] = decode(self._read_registers(start, count))
            except rq.ModbusExceptionReply as exc:
                name = rq.EXCEPTION_NAMES.get(exc.code, "unknown exception")
                info["unavailable"][key] = (f"the sensor answered the read of register {start} with Modbus "
                                            f"exception {exc.code}, {name}")
            except ValueError as exc:  # a reply that passed its CRC but does not fit the request
                info["unavailable"][key] = f"the reply to the read of register {start} was malformed: {exc}"
            except TimeoutError as exc:  # an older firmware or another device: do not wait for each item
                for later, *_ in reads[i:]:
                    info["unavailable"][later] = str(exc)
                break
        return info

    def _read_registers(self, start: int, count: int) -> tuple[int, ...]:
        """Function 3 of ``count`` registers from ``start``: the registers, or ModbusExceptionReply, or
        TimeoutError when no valid reply came within ``devices.robotiq_info_timeout_s``."""
        ser = self._ser
        timeout = self.cfg.robotiq_info_timeout_s
        self._write(rq.encode_read_holding_registers(self.slave_id, start, count))
        buf = bytearray()
        deadline = time.monotonic() + timeout
        while True:
            found = rq.find_reply(buf, self.slave_id, 0x03)
            if found is not None:
                return rq.decode_read_holding_registers_reply(bytes(buf[found[0] : found[1]]), self.slave_id,
                                                              count)
            if time.monotonic() >= deadline:
                raise TimeoutError(f"no reply to a Modbus read of register {start} (slave {self.slave_id}) in "
                                   f"{timeout:.1f} s (devices.robotiq_info_timeout_s)")
            buf += ser.read(max(ser.in_waiting, 1))

    def _close(self) -> None:
        ser = self._ser
        if ser is not None:
            try:
                self._write(rq.jam_signal(self.cfg.robotiq_jam_bytes))
            except Exception:  # noqa: BLE001 - the port may already be gone
                pass
        super()._close()

    def _sample(self, t: float, seq: int, frame: rq.RtuFrame) -> WrenchSample:
        if self._zero_wanted:
            self._offset = tuple(frame.raw)
            self._zero_wanted = False
        off = self._offset
        raw = frame.raw
        f, m = rq.FORCE_SCALE, rq.TORQUE_SCALE
        w = ((raw[0] - off[0]) / f, (raw[1] - off[1]) / f, (raw[2] - off[2]) / f,
             (raw[3] - off[3]) / m, (raw[4] - off[4]) / m, (raw[5] - off[5]) / m)
        return _wrench_sample(t, seq, w)

    def _is_nan(self, sample: WrenchSample) -> bool:
        return False  # int16 counts cannot be NaN

    @property
    def zero_offset(self) -> tuple[float, ...]:
        """The wrench subtracted by the software zero, N and N·m (zeros when not zeroed)."""
        o = self._offset
        return tuple(v / rq.FORCE_SCALE for v in o[:3]) + tuple(v / rq.TORQUE_SCALE for v in o[3:])

    def zero(self, timeout_s: float = 1.0) -> tuple[float, ...]:
        """Software zero: the next frame becomes the offset. Returns it; DeviceError if no frame came."""
        if not self.running:
            raise DeviceError("robotiq-serial: cannot zero: the reader is not running; call start() first")
        seq0 = self.table.seq
        self._zero_wanted = True
        deadline = time.monotonic() + timeout_s
        while self._zero_wanted or self.table.seq <= seq0:
            if time.monotonic() >= deadline:
                self._zero_wanted = False
                raise DeviceError(
                    f"robotiq-serial: cannot zero: no frame in {timeout_s:.1f} s on {self.device} "
                    f"({self.last_error or 'no error reported'})"
                )
            time.sleep(0.002)
        return self.zero_offset

    def clear_zero(self) -> None:
        """Forget the software zero (raw readings again)."""
        self._offset = (0,) * 6

