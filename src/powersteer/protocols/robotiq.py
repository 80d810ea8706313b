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
    stops the stream.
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
