"""Robotiq FT: Modbus CRC against published values, RTU frames, the ASCII 63351 stream."""

import pytest
from hypothesis import HealthCheck, assume, given
from hypothesis import strategies as st

from fuzz_helpers import feed_all, fuzz_settings
from powersteer.protocols import robotiq as rq

FUZZ = fuzz_settings(HealthCheck.filter_too_much)


# ----------------------------------------------------------------------------- CRC, Modbus requests
def test_crc16_modbus_published_check_values():
    # CRC-16/MODBUS catalogue check value for the ASCII string "123456789"
    assert rq.crc16_modbus(b"123456789") == 0x4B37
    # the well-known Modbus example: read 10 holding registers from slave 1 -> CRC bytes C5 CD
    assert rq.encode_read_holding_registers(1, 0, 10) == bytes.fromhex("01 03 00 00 00 0A C5 CD")
    assert rq.check_crc(bytes.fromhex("01 03 00 00 00 0A C5 CD"))
    assert not rq.check_crc(bytes.fromhex("01 03 00 00 00 0A C5 CE"))


def test_start_stream_request_and_echo():
    assert rq.start_stream_request() == bytes.fromhex("09 10 01 9A 00 01 02 02 00 CD CA")
    echo = rq.start_stream_reply()
    assert echo[:6] == bytes.fromhex("09 10 01 9A 00 01") and rq.check_crc(echo)
    assert rq.decode_write_registers_reply(echo) == (9, 410, 1)
    with pytest.raises(ValueError, match="bad CRC"):
        rq.decode_write_registers_reply(echo[:-1] + bytes([echo[-1] ^ 1]))
    # FT 300-S manual read example: the manual prints CRC 04 A6, the standard CRC gives 84 A6 (see notes)
    assert rq.encode_read_holding_registers(9, 180, 6) == bytes.fromhex("09 03 00 B4 00 06 84 A6")


def test_jam_and_zero_commands():
    assert rq.jam_signal(50) == b"\xff" * 50
    assert rq.SET_ZERO_COMMAND == b"SET ZRO" and len(rq.SET_ZERO_COMMAND) == 7


# ----------------------------------------------------------------------------- RTU stream frames
def test_rtu_frame_layout_example():
    frame = rq.encode_rtu_frame([1.23, -4.56, 7.89, 0.123, -0.456, 0.789])
    assert frame == bytes.fromhex("20 4e 7b 00 38 fe 15 03 7b 00 38 fe 15 03 d5 03")
    (f,) = rq.RtuStreamDecoder().feed(frame)
    assert f.raw == (123, -456, 789, 123, -456, 789)
    assert f.wrench == (1.23, -4.56, 7.89, 0.123, -0.456, 0.789)


def test_rtu_out_of_range_is_a_clear_error():
    with pytest.raises(ValueError, match="int16 stream range"):
        rq.encode_rtu_frame([400.0, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="NaN"):
        rq.encode_rtu_frame([float("nan"), 0, 0, 0, 0, 0])


forces = st.floats(-327.68, 327.67, allow_nan=False)
torques = st.floats(-32.768, 32.767, allow_nan=False)
wrenches = st.tuples(forces, forces, forces, torques, torques, torques)


@FUZZ
@given(wrenches)
def test_rtu_round_trip_is_exact_to_the_quantisation(w):
    (f,) = rq.RtuStreamDecoder().feed(rq.encode_rtu_frame(w))
    assert f.wrench == rq.quantize_rtu(w)
    assert all(abs(a - b) <= 0.005 + 1e-12 for a, b in zip(f.wrench[:3], w[:3], strict=True))
    assert all(abs(a - b) <= 0.0005 + 1e-12 for a, b in zip(f.wrench[3:], w[3:], strict=True))


def clean_frame(w) -> bytes:
    frame = rq.encode_rtu_frame(w)
    assume(rq.STREAM_HEADER not in frame[1:])  # keeps the counters exact (documented limit)
    return frame


@FUZZ
@given(
    st.binary(max_size=80).map(lambda b: b.replace(b"\x20", b"\x21")),
    st.lists(wrenches, min_size=1, max_size=6),
    st.lists(st.integers(0, 10**6), max_size=10),
)
def test_rtu_frames_after_garbage_any_chunking(garbage, ws, cuts):
    frames = [clean_frame(w) for w in ws]
    stream = rq.start_stream_reply() + garbage + b"".join(frames)
    assume(rq.STREAM_HEADER not in rq.start_stream_reply())
    dec = rq.RtuStreamDecoder()
    got = feed_all(dec, stream, cuts)
    assert [f.wrench for f in got] == [rq.quantize_rtu(w) for w in ws]
    assert (dec.frames_ok, dec.frames_bad, dec.bytes_discarded, dec.pending) == (
        len(ws),
        0,
        len(garbage) + 8,
        0,
    )


@FUZZ
@given(
    st.lists(
        st.tuples(wrenches, st.sampled_from(["good", "truncated", "bad_crc"]), st.integers(2, 15)),
        min_size=1,
        max_size=8,
    ),
    wrenches,
    st.lists(st.integers(0, 10**6), max_size=10),
)
def test_rtu_truncated_and_bad_crc_frames_are_counted_exactly(items, last, cuts):
    parts, expected, n_bad = [], [], 0
    for w, kind, k in items:
        frame = clean_frame(w)
        if kind == "good":
            parts.append(frame)
            expected.append(rq.quantize_rtu(w))
        elif kind == "truncated":
            parts.append(frame[:k])
            n_bad += 1
        else:
            broken = frame[:14] + bytes([frame[14] ^ 0x5A, frame[15]])
            assume(rq.STREAM_HEADER not in broken[1:])
            parts.append(broken)
            n_bad += 1
    parts.append(clean_frame(last))
    expected.append(rq.quantize_rtu(last))
    stream = b"".join(parts)
    # a truncated frame's 16-byte window (itself + the next bytes) must not pass the CRC by chance (2^-16)
    off = 0
    for p in parts:
        if len(p) < 16:
            assume(not rq.check_crc(stream[off : off + 16]))
        off += len(p)
    dec = rq.RtuStreamDecoder()
    got = feed_all(dec, stream, cuts)
    assert [f.wrench for f in got] == expected
    assert dec.frames_bad == n_bad
    assert dec.bytes_discarded == len(stream) - 16 * len(expected)


@FUZZ
@given(st.binary(max_size=300), st.lists(st.integers(0, 10**6), max_size=8))
def test_rtu_arbitrary_bytes_never_raise(data, cuts):
    dec = rq.RtuStreamDecoder()
    got = feed_all(dec, data, cuts)
    assert 16 * len(got) + dec.bytes_discarded + dec.pending == len(data)
    assert dec.pending <= 15
    ref = rq.RtuStreamDecoder()
    assert ref.feed(data) == got and ref.frames_bad == dec.frames_bad


# ----------------------------------------------------------------------------- ASCII stream (63351)
def test_ascii_format_and_several_frames_per_read():
    frame = rq.encode_ascii_frame([0.12, -3.4, 5.6, 0.0, 0.0, 0.0])
    assert frame == b"( 0.12 , -3.40 , 5.60 , 0.000 , 0.000 , 0.000 )"
    dec = rq.AsciiStreamDecoder()
    got = dec.feed(frame + frame + b"( 1.5 , 2 , 3 , 4 , 5 , 6 )\n( 1e1,2,3,4,5,-.5)" + b"( 7.00 , 8")
    assert [f.wrench for f in got] == [
        (0.12, -3.4, 5.6, 0.0, 0.0, 0.0),
        (0.12, -3.4, 5.6, 0.0, 0.0, 0.0),
        (1.5, 2.0, 3.0, 4.0, 5.0, 6.0),
        (10.0, 2.0, 3.0, 4.0, 5.0, -0.5),
    ]
    assert dec.pending == len(b"( 7.00 , 8")
    assert [f.wrench for f in dec.feed(b".00 , 9 , 1 , 2 , 3 )")] == [(7.0, 8.0, 9.0, 1.0, 2.0, 3.0)]
    assert (dec.frames_bad, dec.bytes_discarded) == (0, 0)


@pytest.mark.parametrize(
    "bad",
    [
        b"( 1 , 2 , 3 , 4 , 5 )",
        b"( 1 , 2 , 3 , 4 , 5 , 6 , 7 )",
        b"( nan , 2 , 3 , 4 , 5 , 6 )",
        b"( 1 , 2 , x , 4 , 5 , 6 )",
        b"( 1e999 , 2 , 3 , 4 , 5 , 6 )",
        b"( 1 , 2 , 3 , 4 , 5 , 6 ",
        b"()",
    ],
)
def test_ascii_bad_tuples_are_counted(bad):
    good = rq.encode_ascii_frame([1, 2, 3, 4, 5, 6])
    dec = rq.AsciiStreamDecoder()
    got = dec.feed(bad + good)
    assert [f.wrench for f in got] == [(1.0, 2.0, 3.0, 4.0, 5.0, 6.0)]
    assert dec.frames_bad == 1
    # discarded = the bad candidate's bytes, minus separator whitespace outside a candidate (none here)
    assert dec.bytes_discarded == len(bad)


def test_ascii_overlong_candidate():
    dec = rq.AsciiStreamDecoder(max_frame=64)
    got = dec.feed(b"(" + b"1" * 100 + rq.encode_ascii_frame([1, 2, 3, 4, 5, 6]))
    assert len(got) == 1 and dec.frames_bad == 1 and dec.bytes_discarded == 101


ascii_w = st.tuples(*[st.floats(-5000, 5000, allow_nan=False)] * 6)


@FUZZ
@given(
    st.lists(st.tuples(ascii_w, st.sampled_from([b"", b"\n", b"\r\n", b" "])), min_size=1, max_size=6),
    st.binary(max_size=60).map(lambda b: b.replace(b"(", b"")),
    st.lists(st.integers(0, 10**6), max_size=10),
)
def test_ascii_round_trip_after_garbage_any_chunking(items, garbage, cuts):
    stream = garbage + b"".join(rq.encode_ascii_frame(w, term) for w, term in items)
    dec = rq.AsciiStreamDecoder()
    got = feed_all(dec, stream, cuts)
    assert [f.wrench for f in got] == [rq.quantize_ascii(w) for w, _ in items]
    assert dec.frames_bad == 0
    assert dec.bytes_discarded == len(garbage.translate(None, b" \t\r\n"))


@FUZZ
@given(st.binary(max_size=300), st.lists(st.integers(0, 10**6), max_size=8))
def test_ascii_arbitrary_bytes_never_raise(data, cuts):
    dec = rq.AsciiStreamDecoder()
    got = feed_all(dec, data, cuts)
    ref = rq.AsciiStreamDecoder()
    assert ref.feed(data) == got
    assert (ref.frames_ok, ref.frames_bad, ref.bytes_discarded) == (
        dec.frames_ok,
        dec.frames_bad,
        dec.bytes_discarded,
    )
    assert dec.frames_ok == len(got)
