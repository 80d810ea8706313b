"""Robotiq FT-150 / FT-300 force-torque sensor: pure codecs.

Two links (see the project's protocol notes, section 2):

(a) **Through the UR controller** (Robotiq URCap): TCP 63351 streams ASCII tuples
    ``( Fx , Fy , Fz , Mx , My , Mz )`` in N and N·m; TCP 63350 accepts the 7-byte command ``SET ZRO``
    (the URCap's ``rq_set_zero()``; a software offset in the driver).
    **Unconfirmed** (no Robotiq document found): the exact whitespace and number formatting, whether any
    terminator follows a tuple, the rate, and the frame the values are in. The decoder therefore scans for
    ``(`` ... ``)``, accepts any whitespace and any plain decimal or exponent notation, and needs no
    terminator; the encoder writes ``"( %.2f , %.2f , %.2f , %.3f , %.3f , %.3f )"`` (the format of a public,
    non-authoritative design note).

(b) **Direct RS-485/USB, Modbus RTU** (FT-150/300 manual, ros-industrial/robotiq ``rq_sensor_com.cpp``):
    19200 8N1, slave 9. Writing 0x0200 to holding register 410 (function 16) starts a stream of 16-byte
    frames ``20 4E`` + six little-endian int16 (Fx, Fy, Fz in 1/100 N; Mx, My, Mz in 1/1000 N·m) + a
    Modbus CRC-16 over the first 14 bytes (low byte first). A series of 0xFF bytes (about 50 over 0.5 s)
    stops the stream. Outside the stream the sensor answers function 3 (read holding registers): 180-185
    the wrench in the stream's counts, 190-192 the accelerometer (1/1000 g), 500-502 the firmware version,
    510-513 the serial number, 514 the production year; exception replies for anything else.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Sequence
from typing import NamedTuple

from ._stream import StreamDecoder

__all__ = [
    "SET_ZERO_COMMAND",
    "ASCII_FORMAT",
    "AsciiFrame",
    "AsciiStreamDecoder",
    "encode_ascii_frame",
    "quantize_ascii",
    "MODBUS_SLAVE_ID",
    "STREAM_START_REGISTER",
    "STREAM_START_VALUE",
    "STREAM_HEADER",
    "STREAM_FRAME_SIZE",
    "JAM_BYTE",
    "FORCE_SCALE",
    "TORQUE_SCALE",
    "crc16_modbus",
    "append_crc",
    "check_crc",
    "encode_write_registers",
    "encode_write_registers_reply",
    "decode_write_registers_reply",
    "encode_read_holding_registers",
    "encode_read_holding_registers_reply",
    "decode_read_holding_registers_request",
    "decode_read_holding_registers_reply",
    "encode_exception_reply",
    "request_size",
    "find_reply",
    "ModbusExceptionReply",
    "EXCEPTION_NAMES",
    "ILLEGAL_FUNCTION",
    "ILLEGAL_DATA_ADDRESS",
    "ILLEGAL_DATA_VALUE",
    "MAX_READ_REGISTERS",
    "WRENCH_REGISTER",
    "ACCELEROMETER_REGISTER",
    "ACCEL_SCALE",
    "STANDARD_GRAVITY",
    "FIRMWARE_REGISTER",
    "FIRMWARE_REGISTERS",
    "SERIAL_NUMBER_REGISTER",
    "SERIAL_NUMBER_REGISTERS",
    "PRODUCTION_YEAR_REGISTER",
    "wrench_counts",
    "signed16",
    "encode_serial_number",
    "decode_serial_number",
    "encode_firmware_version",
    "decode_firmware_version",
    "start_stream_request",
    "start_stream_reply",
    "jam_signal",
    "RtuFrame",
    "RtuStreamDecoder",
    "encode_rtu_frame",
    "quantize_rtu",
]

# --------------------------------------------------------------------------------------------
# (a) ASCII stream (TCP 63351) and the zero command (TCP 63350)
# --------------------------------------------------------------------------------------------
SET_ZERO_COMMAND = b"SET ZRO"
ASCII_FORMAT = "( {:.2f} , {:.2f} , {:.2f} , {:.3f} , {:.3f} , {:.3f} )"

_NUMBER_RE = re.compile(rb"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?")
_NAN_RE = re.compile(rb"[+-]?nan", re.IGNORECASE)
_WHITESPACE = b" \t\r\n"


class AsciiFrame(NamedTuple):
    """One tuple of the 63351 stream: [Fx, Fy, Fz, Mx, My, Mz] in N and N·m."""

    wrench: tuple[float, float, float, float, float, float]


def _check_wrench(wrench: Sequence[float], allow_nan: bool = False) -> tuple[float, ...]:
    w = tuple(float(v) for v in wrench)
    if len(w) != 6:
        raise ValueError(f"a wrench has 6 components (Fx, Fy, Fz, Mx, My, Mz), got {len(w)}")
    if not all(math.isfinite(v) or (allow_nan and math.isnan(v)) for v in w):
        raise ValueError(f"wrench {w} has a NaN or infinite component; the sensor never sends those")
    return w


def encode_ascii_frame(wrench: Sequence[float], terminator: bytes = b"", allow_nan: bool = False) -> bytes:
    """One tuple as the URCap streams it: forces with 2 decimals, torques with 3.

    ``allow_nan=True`` (for fault injection) writes a NaN component as ``nan``, as C's ``printf("%.2f")``
    does; what the URCap really sends for a NaN is unconfirmed.
    """
    w = _check_wrench(wrench, allow_nan)
    return ASCII_FORMAT.format(*w).encode("ascii") + terminator


def quantize_ascii(wrench: Sequence[float]) -> tuple[float, ...]:
    """Exactly the values :class:`AsciiStreamDecoder` returns for ``encode_ascii_frame(wrench)``."""
    w = _check_wrench(wrench)
    return tuple(float(f"{v:.2f}") for v in w[:3]) + tuple(float(f"{v:.3f}") for v in w[3:])


def _parse_tuple(content: bytes, allow_nan: bool = False) -> tuple[float, ...] | None:
    parts = content.split(b",")
    if len(parts) != 6:
        return None
    vals = []
    for p in parts:
        p = p.strip()
        if allow_nan and _NAN_RE.fullmatch(p):
            vals.append(math.nan)
            continue
        if not _NUMBER_RE.fullmatch(p):
            return None
        v = float(p)
        if not math.isfinite(v):  # e.g. 1e999
            return None
        vals.append(v)
    return tuple(vals)


class AsciiStreamDecoder(StreamDecoder[AsciiFrame]):
    """Incremental decoder of the 63351 ASCII stream.

    A frame is ``(`` + six comma-separated numbers (any surrounding whitespace) + ``)``. Between frames,
    whitespace is a separator; any other byte is garbage (``bytes_discarded``). ``frames_bad`` counts
    candidates that started with ``(`` but did not make a frame: the content between the brackets was not six
    finite numbers, a new ``(`` arrived before the ``)`` (a truncated tuple), or no ``)`` came within
    ``max_frame`` bytes. The bytes of a bad candidate count as discarded.

    Exactness: counts are exact unless garbage itself contains ``(``: each ``(`` in garbage starts a candidate
    that ends as one bad frame.

    ``allow_nan=True`` accepts ``nan`` (any case, optional sign) as a component and delivers it as NaN, so a
    reader can pass it on to the controller's input check instead of losing the frame; by default such a
    tuple is a bad frame.
    """

    def __init__(self, max_frame: int = 256, allow_nan: bool = False) -> None:
        super().__init__()
        if max_frame < 2:
            raise ValueError("max_frame must be at least 2 bytes")
        self.max_frame = max_frame
        self.allow_nan = bool(allow_nan)

    def _scan(self, out: list[AsciiFrame]) -> int:
        buf = self._buf
        n = len(buf)
        pos = 0
        while pos < n:
            start = buf.find(b"(", pos)
            stop = n if start == -1 else start
            # garbage / separators before the next '('
            self.bytes_discarded += len(bytes(buf[pos:stop]).translate(None, _WHITESPACE))
            if start == -1:
                return n
            limit = min(n, start + self.max_frame)
            j = start + 1
            while j < limit and buf[j] != 0x29 and buf[j] != 0x28:  # ')' '('
                j += 1
            if j == limit:
                if limit - start >= self.max_frame:
                    self.frames_bad += 1
                    self.bytes_discarded += self.max_frame
                    pos = start + self.max_frame
                    continue
                return start  # wait for more
            if buf[j] == 0x28:  # '(' before ')': truncated tuple
                self.frames_bad += 1
                self.bytes_discarded += j - start
                pos = j
                continue
            vals = _parse_tuple(bytes(buf[start + 1 : j]), self.allow_nan)
            if vals is None:
                self.frames_bad += 1
                self.bytes_discarded += j + 1 - start
            else:
                out.append(AsciiFrame(vals))  # type: ignore[arg-type]
                self.frames_ok += 1
            pos = j + 1
        return pos


# --------------------------------------------------------------------------------------------
# (b) Modbus RTU
# --------------------------------------------------------------------------------------------
MODBUS_SLAVE_ID = 9
STREAM_START_REGISTER = 410
STREAM_START_VALUE = 0x0200
STREAM_HEADER = b"\x20\x4e"
STREAM_FRAME_SIZE = 16
JAM_BYTE = 0xFF
FORCE_SCALE = 100.0  # counts per N
TORQUE_SCALE = 1000.0  # counts per N·m
_FC_READ_HOLDING = 0x03
_FC_WRITE_MULTIPLE = 0x10


def crc16_modbus(data: bytes | bytearray | memoryview) -> int:
    """Modbus CRC-16: init 0xFFFF, reflected polynomial 0xA001.

    This is CRC-16/MODBUS, whose catalogue check value is crc("123456789") = 0x4B37.
    """
    crc = 0xFFFF
    for b in bytes(data):
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def append_crc(data: bytes) -> bytes:
    """``data`` + its CRC, low byte first (as Modbus RTU sends it)."""
    return bytes(data) + struct.pack("<H", crc16_modbus(data))


def check_crc(frame: bytes) -> bool:
    """True when the last two bytes are the CRC (low byte first) of the rest."""
    return len(frame) >= 3 and crc16_modbus(frame[:-2]) == (frame[-2] | (frame[-1] << 8))


def _u16(v: int, what: str) -> int:
    if not 0 <= v <= 0xFFFF:
        raise ValueError(f"{what} {v} does not fit 16 bits")
    return v


def encode_write_registers(slave: int, start: int, values: Sequence[int]) -> bytes:
    """Function 16 (write multiple holding registers) request with CRC."""
    if not 1 <= slave <= 247:
        raise ValueError(f"Modbus slave id {slave} must be 1..247 (the Robotiq sensor is {MODBUS_SLAVE_ID})")
    if not 1 <= len(values) <= 123:
        raise ValueError(f"function 16 writes 1..123 registers, got {len(values)}")
    body = struct.pack(
        ">BBHHB", slave, _FC_WRITE_MULTIPLE, _u16(start, "register"), len(values), 2 * len(values)
    )
    body += b"".join(struct.pack(">H", _u16(v, "register value")) for v in values)
    return append_crc(body)


def encode_write_registers_reply(slave: int, start: int, count: int) -> bytes:
    """The slave's echo of a function-16 request: slave, 0x10, start, count, CRC (8 bytes)."""
    return append_crc(
        struct.pack(">BBHH", slave, _FC_WRITE_MULTIPLE, _u16(start, "register"), _u16(count, "count"))
    )


def decode_write_registers_reply(frame: bytes) -> tuple[int, int, int]:
    """(slave, start, count) of a function-16 reply; ValueError on a bad length, function or CRC."""
    if len(frame) != 8:
        raise ValueError(f"Modbus write reply must be 8 bytes, got {len(frame)}")
    if not check_crc(frame):
        raise ValueError(f"Modbus write reply {frame.hex(' ')} has a bad CRC")
    slave, fc, start, count = struct.unpack(">BBHH", frame[:6])
    if fc != _FC_WRITE_MULTIPLE:
        raise ValueError(f"Modbus reply function 0x{fc:02x} (0x90 = exception), expected 0x10")
    return slave, start, count


def encode_read_holding_registers(slave: int, start: int, count: int) -> bytes:
    """Function 3 request (e.g. registers 180..185 for the wrench)."""
    if not 1 <= count <= 125:
        raise ValueError(f"function 3 reads 1..125 registers, got {count}")
    return append_crc(struct.pack(">BBHH", slave, _FC_READ_HOLDING, _u16(start, "register"), count))


# Function 3 (read holding registers) and exception replies, per the Modbus application protocol:
# request  [slave, 03, start_hi, start_lo, count_hi, count_lo, crc_lo, crc_hi]
# reply    [slave, 03, 2*count, registers big-endian..., crc_lo, crc_hi]
# exception [slave, function | 0x80, code, crc_lo, crc_hi]
ILLEGAL_FUNCTION = 1
ILLEGAL_DATA_ADDRESS = 2
ILLEGAL_DATA_VALUE = 3
EXCEPTION_NAMES = {
    ILLEGAL_FUNCTION: "illegal function",
    ILLEGAL_DATA_ADDRESS: "illegal data address",
    ILLEGAL_DATA_VALUE: "illegal data value",
    4: "slave device failure",
    6: "slave device busy",
}
MAX_READ_REGISTERS = 125  # the Modbus limit of one function-3 read

# Holding registers of the FT-150/300 (protocols.md §2.2; the identity registers and their decoding as
# ros-industrial/robotiq rq_sensor_com.cpp reads them)
WRENCH_REGISTER = 180  # 180..185: Fx, Fy, Fz in 1/100 N, Mx, My, Mz in 1/1000 N·m, int16
ACCELEROMETER_REGISTER = 190  # 190..192: accelerometer in 1/1000 g, int16
ACCEL_SCALE = 1000.0  # counts per g
STANDARD_GRAVITY = 9.80665  # m/s² per g (the unit's definition)
FIRMWARE_REGISTER = 500  # 500..502: 3 characters and 3 version numbers, one byte each
FIRMWARE_REGISTERS = 3
SERIAL_NUMBER_REGISTER = 510  # 510..513: 3 characters, then a 32-bit number (low word in 512)
SERIAL_NUMBER_REGISTERS = 4
PRODUCTION_YEAR_REGISTER = 514  # the year as an unsigned number

# request lengths of the standard functions: 1-6 are fixed 8-byte frames; 15 and 16 carry a byte count
_FIXED_REQUEST = frozenset((1, 2, 3, 4, 5, 6))
_COUNTED_REQUEST = frozenset((15, 16))


class ModbusExceptionReply(ValueError):
    """The slave answered a request with a Modbus exception (``code``: 2 = illegal data address, ...)."""

    def __init__(self, slave: int, function: int, code: int) -> None:
        self.slave = slave
        self.function = function
        self.code = code
        name = EXCEPTION_NAMES.get(code, "unknown exception")
        super().__init__(f"slave {slave} answered function {function} with Modbus exception {code} ({name})")


def _register(v: int) -> int:
    """A register's 16 bits from a signed (int16) or unsigned (uint16) value."""
    if not -0x8000 <= v <= 0xFFFF:
        raise ValueError(f"register value {v} does not fit 16 bits")
    return v & 0xFFFF


def signed16(reg: int) -> int:
    """A register's 16 bits read as int16 (the wrench and accelerometer registers are signed)."""
    reg = _u16(reg, "register value")
    return reg - 0x10000 if reg & 0x8000 else reg


def encode_read_holding_registers_reply(slave: int, values: Sequence[int]) -> bytes:
    """The slave's reply to function 3: slave, 0x03, byte count, the registers big-endian, CRC.

    ``values`` are register contents, unsigned (0..65535) or signed (-32768..-1 are sent as two's complement).
    """
    if not 1 <= len(values) <= MAX_READ_REGISTERS:
        raise ValueError(f"function 3 returns 1..{MAX_READ_REGISTERS} registers, got {len(values)}")
    body = struct.pack(">BBB", slave, _FC_READ_HOLDING, 2 * len(values))
    body += struct.pack(f">{len(values)}H", *(_register(int(v)) for v in values))
    return append_crc(body)


def encode_exception_reply(slave: int, function: int, code: int) -> bytes:
    """An exception reply: slave, function | 0x80, code, CRC (5 bytes)."""
    if not 1 <= function <= 0x7F:
        raise ValueError(f"Modbus function code {function} must be 1..127")
    if not 1 <= code <= 0xFF:
        raise ValueError(f"Modbus exception code {code} must be 1..255")
    return append_crc(bytes((slave, function | 0x80, code)))


def decode_read_holding_registers_request(frame: bytes) -> tuple[int, int, int]:
    """(slave, start, count) of an 8-byte function-3 request; ValueError on a bad length, function or CRC.

    ``count`` is returned as sent (also 0 or above 125: the slave answers those with exception 3).
    """
    if len(frame) != 8:
        raise ValueError(f"a Modbus read request is 8 bytes, got {len(frame)}")
    if not check_crc(frame):
        raise ValueError(f"Modbus read request {bytes(frame).hex(' ')} has a bad CRC")
    slave, fc, start, count = struct.unpack(">BBHH", frame[:6])
    if fc != _FC_READ_HOLDING:
        raise ValueError(f"Modbus request function 0x{fc:02x}, expected 0x03 (read holding registers)")
    return slave, start, count


def decode_read_holding_registers_reply(frame: bytes, slave: int, count: int) -> tuple[int, ...]:
    """The ``count`` registers (unsigned) of a function-3 reply from ``slave``.

    Raises :class:`ModbusExceptionReply` for an exception reply, ValueError for a bad CRC, length, slave
    or function.
    """
    frame = bytes(frame)
    if len(frame) < 5:
        raise ValueError(f"a Modbus reply has at least 5 bytes, got {len(frame)}")
    if not check_crc(frame):
        raise ValueError(f"Modbus reply {frame.hex(' ')} has a bad CRC")
    if frame[0] != slave:
        raise ValueError(f"Modbus reply from slave {frame[0]}, expected slave {slave}")
    if frame[1] == _FC_READ_HOLDING | 0x80 and len(frame) == 5:
        raise ModbusExceptionReply(slave, _FC_READ_HOLDING, frame[2])
    if frame[1] != _FC_READ_HOLDING:
        raise ValueError(f"Modbus reply function 0x{frame[1]:02x}, expected 0x03 (or the exception 0x83)")
    if frame[2] != 2 * count or len(frame) != 5 + 2 * count:
        raise ValueError(
            f"Modbus read reply carries {frame[2]} data bytes in a {len(frame)}-byte frame; {count} registers "
            f"need {2 * count} bytes in {5 + 2 * count}"
        )
    return struct.unpack(f">{count}H", frame[3:-2])


def request_size(buf: bytes | bytearray) -> int | None:
    """The length of the request frame that starts ``buf`` (slave, function, ...), as a slave frames it.

    ``None``: more bytes are needed to tell; ``0``: not a standard function whose length is known (1-6, 15,
    16), so the first byte cannot start a request the slave can check.
    """
    if len(buf) < 2:
        return None
    fc = buf[1]
    if fc in _FIXED_REQUEST:
        return 8
    if fc in _COUNTED_REQUEST:
        return None if len(buf) < 7 else 9 + buf[6]
    return 0


def _reply_size(buf: bytes | bytearray, i: int, function: int) -> int | None:
    fc = buf[i + 1]
    if fc == function | 0x80:
        return 5
    if fc != function:
        return 0
    if function == _FC_READ_HOLDING:
        return None if len(buf) < i + 3 else 5 + buf[i + 2]
    if function == _FC_WRITE_MULTIPLE:
        return 8
    return 0


def find_reply(buf: bytes | bytearray, slave: int, function: int) -> tuple[int, int] | None:
    """``(start, end)`` of the first complete, CRC-valid reply (normal or exception) of ``slave`` to
    ``function`` (3 or 16) in ``buf``; ``None`` when there is none yet (bytes before it are whatever the
    line carried)."""
    n = len(buf)
    i = 0
    while i + 1 < n:
        if buf[i] == slave:
            size = _reply_size(buf, i, function)
            if size and i + size <= n and check_crc(bytes(buf[i : i + size])):
                return i, i + size
        i += 1
    return None


def wrench_counts(wrench: Sequence[float]) -> tuple[int, ...]:
    """The six int16 counts the sensor reports for ``wrench`` (registers 180-185 and the stream frame):
    forces in 1/100 N, torques in 1/1000 N·m, rounded to nearest; ValueError outside the int16 range."""
    return _counts(wrench)


def _text_bytes(text: str, n: int, what: str) -> bytes:
    b = text.encode("ascii", "replace")
    if len(b) != n or not all(0x20 < c < 0x7F for c in b):
        raise ValueError(f"{what}: {text!r} must start with {n} printable ASCII characters (no spaces)")
    return b


def encode_serial_number(serial: str) -> tuple[int, int, int, int]:
    """Registers 510-513 for a serial number written ``ABC-NNNN`` (how rq_sensor_com.cpp prints it:
    3 characters, '-', a number of at least 4 digits that fits 32 bits and is not 0).

    510 = 'A' << 8 | 'B', 511 = 'C' << 8 (its low byte is not read), 512 = the number's low word, 513 its
    high word.
    """
    head, sep, digits = str(serial).partition("-")
    b = _text_bytes(head, 3, "serial number")
    if not sep or not digits.isdigit() or len(digits) < 4 or f"{int(digits):04d}" != digits:
        raise ValueError(
            f"serial number {serial!r} must read ABC-NNNN: 3 characters, '-', at least 4 digits "
            "(no leading zeros beyond 4 digits), e.g. EMU-0001"
        )
    n = int(digits)
    if not 1 <= n <= 0xFFFFFFFF:
        raise ValueError(f"serial number {serial!r}: the number must be 1..4294967295 (32 bits, 0 is 'unknown')")
    return (b[0] << 8 | b[1], b[2] << 8, n & 0xFFFF, n >> 16)


def decode_serial_number(regs: Sequence[int]) -> str:
    """The serial number in registers 510-513 as rq_sensor_com.cpp prints it (``"UNKNOWN"`` for number 0)."""
    if len(regs) != SERIAL_NUMBER_REGISTERS:
        raise ValueError(f"the serial number is {SERIAL_NUMBER_REGISTERS} registers, got {len(regs)}")
    r = [_u16(int(v), "register value") for v in regs]
    n = r[3] << 16 | r[2]
    if n == 0:
        return "UNKNOWN"
    head = bytes((r[0] >> 8, r[0] & 0xFF, r[1] >> 8)).decode("latin-1")
    return f"{head}-{n:04d}"


def encode_firmware_version(version: str) -> tuple[int, int, int]:
    """Registers 500-502 for a firmware version written ``ABC-x.y.z`` (3 characters, then 3 numbers 0..255),
    one byte each: 500 = 'A','B'; 501 = 'C', x; 502 = y, z."""
    head, sep, rest = str(version).partition("-")
    b = _text_bytes(head, 3, "firmware version")
    parts = rest.split(".")
    if not sep or len(parts) != 3 or not all(p.isdigit() and int(p) <= 255 and str(int(p)) == p for p in parts):
        raise ValueError(f"firmware version {version!r} must read ABC-x.y.z with x, y, z in 0..255, e.g. FTS-3.0.2")
    x, y, z = (int(p) for p in parts)
    return (b[0] << 8 | b[1], b[2] << 8 | x, y << 8 | z)


def decode_firmware_version(regs: Sequence[int]) -> str:
    """The firmware version in registers 500-502 as rq_sensor_com.cpp prints it (``"%c%c%c-%u.%u.%u"``)."""
    if len(regs) != FIRMWARE_REGISTERS:
        raise ValueError(f"the firmware version is {FIRMWARE_REGISTERS} registers, got {len(regs)}")
    r = [_u16(int(v), "register value") for v in regs]
    head = bytes((r[0] >> 8, r[0] & 0xFF, r[1] >> 8)).decode("latin-1")
    return f"{head}-{r[1] & 0xFF}.{r[2] >> 8}.{r[2] & 0xFF}"


def start_stream_request(slave: int = MODBUS_SLAVE_ID) -> bytes:
    """``09 10 01 9A 00 01 02 02 00 CD CA``: write 0x0200 to register 410."""
    return encode_write_registers(slave, STREAM_START_REGISTER, [STREAM_START_VALUE])


def start_stream_reply(slave: int = MODBUS_SLAVE_ID) -> bytes:
    """The sensor's echo: ``09 10 01 9A 00 01`` + CRC."""
    return encode_write_registers_reply(slave, STREAM_START_REGISTER, 1)


def jam_signal(count: int) -> bytes:
    """``count`` bytes of 0xFF: the stream-stop signal (the manual sends about 50 over 0.5 s)."""
    if count < 1:
        raise ValueError("the jam signal needs at least one 0xFF byte")
    return bytes([JAM_BYTE]) * count


class RtuFrame(NamedTuple):
    """One 16-byte stream frame: the wrench in N, N·m and the raw int16 counts."""

    wrench: tuple[float, float, float, float, float, float]
    raw: tuple[int, int, int, int, int, int]


_FRAME_BODY = struct.Struct("<6h")


def _counts(wrench: Sequence[float]) -> tuple[int, ...]:
    w = _check_wrench(wrench)
    raw = tuple(round(v * FORCE_SCALE) for v in w[:3]) + tuple(round(v * TORQUE_SCALE) for v in w[3:])
    for i, r in enumerate(raw):
        if not -32768 <= r <= 32767:
            unit, scale = ("N", FORCE_SCALE) if i < 3 else ("N·m", TORQUE_SCALE)
            raise ValueError(
                f"wrench component {i} = {w[i]} {unit} is outside the int16 stream range "
                f"[{-32768 / scale}, {32767 / scale}] {unit}"
            )
    return raw


def encode_rtu_frame(wrench: Sequence[float]) -> bytes:
    """A 16-byte stream frame for ``wrench`` (rounded to 0.01 N and 0.001 N·m)."""
    body = STREAM_HEADER + _FRAME_BODY.pack(*_counts(wrench))
    return append_crc(body)


def quantize_rtu(wrench: Sequence[float]) -> tuple[float, ...]:
    """Exactly the wrench :class:`RtuStreamDecoder` returns for ``encode_rtu_frame(wrench)``."""
    raw = _counts(wrench)
    return tuple(r / FORCE_SCALE for r in raw[:3]) + tuple(r / TORQUE_SCALE for r in raw[3:])


def _crc_ok(buf: bytearray, i: int) -> bool:
    return crc16_modbus(buf[i : i + 14]) == (buf[i + 14] | (buf[i + 15] << 8))


class RtuStreamDecoder(StreamDecoder[RtuFrame]):
    """Incremental decoder of the 16-byte Modbus-RTU stream.

    Scans for ``20 4E``; with 16 bytes from there it checks the CRC over the first 14. A good frame is
    delivered and skipped whole; a bad CRC counts in ``frames_bad`` and the scan resumes one byte later (so a
    truncated frame followed by a good one loses only the truncated one). Bytes before a header, including
    the function-16 echo and jam bytes, count in ``bytes_discarded``.

    A frame cut short and followed by a whole frame passes the CRC by chance with probability 2^-16; such a
    splice always has the whole frame's header inside it, so a candidate with a good CRC is delivered only when
    no good frame starts inside it (it waits for that frame's bytes when a ``20 4E`` starts inside it, which
    a good frame's data rarely holds, and then counts in ``frames_bad``). A frame cut short and followed by
    garbage (no whole frame inside the 16-byte window) is still accepted with probability 2^-16.

    Exactness: ``frames_bad`` is exact when no ``20 4E`` pair occurs inside garbage or inside the bytes of a
    truncated frame other than at its start; a random 16-byte window passes the CRC with probability 2^-16,
    which would deliver a false frame.
    """

    def _scan(self, out: list[RtuFrame]) -> int:
        buf = self._buf
        n = len(buf)
        pos = 0
        while n - pos >= 2:
            i = buf.find(STREAM_HEADER, pos)
            if i == -1:
                keep = 1 if buf[n - 1] == 0x20 else 0
                self.bytes_discarded += n - keep - pos
                return n - keep
            self.bytes_discarded += i - pos
            pos = i
            if n - pos < STREAM_FRAME_SIZE:
                return pos
            good = _crc_ok(buf, pos)
            if good:
                # a frame cut short and followed by a whole one can pass the CRC by chance (2^-16): a good frame
                # whose header lies inside this one wins, so wait for its bytes when one does (a header starting
                # at the last byte needs no check: a splice there passes only if it equals the cut frame)
                inner = buf.find(STREAM_HEADER, pos + 2, pos + STREAM_FRAME_SIZE)
                while inner != -1:
                    if n - inner < STREAM_FRAME_SIZE:
                        return pos
                    if _crc_ok(buf, inner):
                        good = False
                        break
                    inner = buf.find(STREAM_HEADER, inner + 1, pos + STREAM_FRAME_SIZE)
            if good:
                raw = _FRAME_BODY.unpack_from(buf, pos + 2)
                wrench = tuple(r / FORCE_SCALE for r in raw[:3]) + tuple(r / TORQUE_SCALE for r in raw[3:])
                out.append(RtuFrame(wrench, raw))  # type: ignore[arg-type]
                self.frames_ok += 1
                pos += STREAM_FRAME_SIZE
            else:
                self.frames_bad += 1
                self.bytes_discarded += 1
                pos += 1
        return pos
