"""Robotiq FT, Modbus RTU function 3: requests, replies, exceptions and the identity registers' encoding.

Expected frames are written from the Modbus specification (the CRC with a routine of this file), so the
codec is not checked against itself.
"""

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzz_helpers import fuzz_settings
from powersteer.protocols import robotiq as rq

FUZZ = fuzz_settings()


def crc16(data: bytes) -> bytes:
    crc = 0xFFFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return bytes((crc & 0xFF, crc >> 8))


def test_read_reply_and_exception_layout():
    # slave 9, registers 180..181 = -5, 100
    body = bytes((9, 3, 4, 0xFF, 0xFB, 0x00, 0x64))
    assert rq.encode_read_holding_registers_reply(9, [-5, 100]) == body + crc16(body)
    assert rq.decode_read_holding_registers_reply(body + crc16(body), 9, 2) == (0xFFFB, 100)
    assert [rq.signed16(v) for v in (0xFFFB, 100, 0x8000, 0x7FFF)] == [-5, 100, -32768, 32767]
    assert rq.encode_exception_reply(9, 3, 2) == bytes((9, 0x83, 2)) + crc16(bytes((9, 0x83, 2)))
    exc = bytes((9, 0x83, 2)) + crc16(bytes((9, 0x83, 2)))
    with pytest.raises(rq.ModbusExceptionReply, match="exception 2 \\(illegal data address\\)") as info:
        rq.decode_read_holding_registers_reply(exc, 9, 6)
    assert info.value.code == 2 and info.value.function == 3
    assert rq.decode_read_holding_registers_request(bytes.fromhex("09 03 00 B4 00 06 84 A6")) == (9, 180, 6)


def test_read_reply_errors_are_named():
    good = rq.encode_read_holding_registers_reply(9, [1, 2])
    with pytest.raises(ValueError, match="bad CRC"):
        rq.decode_read_holding_registers_reply(good[:-1] + bytes([good[-1] ^ 1]), 9, 2)
    with pytest.raises(ValueError, match="from slave 9, expected slave 5"):
        rq.decode_read_holding_registers_reply(good, 5, 2)
    with pytest.raises(ValueError, match="3 registers need 6 bytes"):
        rq.decode_read_holding_registers_reply(good, 9, 3)
    with pytest.raises(ValueError, match="1..125 registers"):
        rq.encode_read_holding_registers_reply(9, [0] * 126)
    with pytest.raises(ValueError, match="does not fit 16 bits"):
        rq.encode_read_holding_registers_reply(9, [70000])


def test_request_size_frames_the_standard_functions():
    assert rq.request_size(b"\x09") is None
    assert rq.request_size(b"\x09\x03") == 8
    assert rq.request_size(b"\x09\x06") == 8
    assert rq.request_size(b"\x09\x10\x01\x9a\x00") is None
    assert rq.request_size(rq.start_stream_request()) == 11
    assert rq.request_size(b"\x09\x2b") == 0  # not a function of known length


@given(st.binary(max_size=40), st.lists(st.integers(0, 0xFFFF), min_size=1, max_size=10), st.binary(max_size=10))
@FUZZ
def test_find_reply_after_garbage(pre, regs, post):
    reply = rq.encode_read_holding_registers_reply(9, regs)
    buf = pre + reply + post
    found = rq.find_reply(buf, 9, 3)
    assert found is not None
    i, j = found
    # a valid-CRC reply inside the garbage may come first (2^-16 per candidate); otherwise it is ours
    if i == len(pre):
        assert buf[i:j] == reply
        assert rq.decode_read_holding_registers_reply(buf[i:j], 9, len(regs)) == tuple(regs)


def test_find_reply_waits_for_a_whole_frame_and_takes_exceptions():
    reply = rq.encode_read_holding_registers_reply(9, [180, 181, 182])
    assert rq.find_reply(reply[:-1], 9, 3) is None  # incomplete
    assert rq.find_reply(reply, 5, 3) is None  # another slave's
    assert rq.find_reply(b"\xff\xff" + reply, 9, 3) == (2, 2 + len(reply))
    exc = rq.encode_exception_reply(9, 3, 2)
    assert rq.find_reply(b"\x20\x4e" + exc, 9, 3) == (2, 7)
    echo = rq.start_stream_reply()
    assert rq.find_reply(echo, 9, 16) == (0, 8) and rq.find_reply(echo, 9, 3) is None


def test_serial_number_and_firmware_as_rq_sensor_com_prints_them():
    regs = rq.encode_serial_number("EMU-0001")
    assert regs == (ord("E") << 8 | ord("M"), ord("U") << 8, 1, 0)
    assert rq.decode_serial_number(regs) == "EMU-0001"
    big = rq.encode_serial_number("FTS-4000000000")
    assert big[3] << 16 | big[2] == 4_000_000_000 and rq.decode_serial_number(big) == "FTS-4000000000"
    assert rq.decode_serial_number((0x4654, 0x5300, 0, 0)) == "UNKNOWN"  # number 0
    for bad in ("EMU-1", "EM-0001", "EMU0001", "EMU-00001", "EMU-0000", "E U-0001", "EMU-99999999999"):
        with pytest.raises(ValueError, match="serial number"):
            rq.encode_serial_number(bad)
    fw = rq.encode_firmware_version("FTS-3.0.2")
    assert fw == (ord("F") << 8 | ord("T"), ord("S") << 8 | 3, 0 << 8 | 2)
    assert rq.decode_firmware_version(fw) == "FTS-3.0.2"
    for bad in ("FTS-3.0", "FTS-256.0.1", "FT-3.0.2", "FTS-3.00.2"):
        with pytest.raises(ValueError, match="firmware version"):
            rq.encode_firmware_version(bad)


@given(st.lists(st.floats(-300, 300), min_size=3, max_size=3), st.lists(st.floats(-30, 30), min_size=3, max_size=3))
@FUZZ
def test_wrench_counts_are_the_stream_frames_counts(f, m):
    w = f + m
    frame = rq.encode_rtu_frame(w)
    assert rq.wrench_counts(w) == struct.unpack("<6h", frame[2:14])
