"""Variense FSE103: both frame layouts, layout detection, float32 round trips, garbage and bad frames."""

import struct

import pytest
from hypothesis import HealthCheck, assume, given
from hypothesis import strategies as st

from fuzz_helpers import feed_all, fuzz_settings
from powersteer.protocols import variense as vr
from splice_helpers import SIZE, two_parses

FUZZ = fuzz_settings(HealthCheck.filter_too_much)


def test_public_frame_bytes():
    # 1.0f = 3F800000, -2.0f = C0000000, 0.5f = 3F000000 (IEEE 754 single, big-endian)
    frame = vr.encode_frame([1.0, -2.0, 0.5], timestamp=0x01020304, kind="f")
    assert frame == bytes.fromhex("0D 14 66 01020304 3F800000 C0000000 3F000000 FF")
    assert vr.encode_frame([1.0, -2.0, 0.5], 0x01020304, kind="r")[2] == ord("r")
    seed = vr.encode_frame([1.0, -2.0, 0.5], timestamp=0x01020304, layout="seed")
    assert seed == bytes.fromhex("00 01020304 3F800000 C0000000 3F000000 FF")
    assert len(frame) == vr.PUBLIC_SIZE == 20 and len(seed) == vr.SEED_SIZE == 18


def test_commands_and_errors():
    assert (vr.CMD_ZERO, vr.CMD_FORCE, vr.CMD_RAW) == (b"z", b"f", b"r")
    assert vr.parse_commands(b"zxfr\n") == ["zero", "force", "raw"]
    with pytest.raises(ValueError, match="float32"):
        vr.encode_frame([1e39, 0, 0])
    with pytest.raises(ValueError, match="'f'"):
        vr.encode_frame([0, 0, 0], kind="x")
    with pytest.raises(ValueError, match="uint32"):
        vr.encode_frame([0, 0, 0], timestamp=-1)


f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
stamps = st.integers(0, 2**32 - 1)


@FUZZ
@given(
    st.lists(st.tuples(st.tuples(f32, f32, f32), stamps, st.sampled_from("fr")), min_size=2, max_size=6),
    st.sampled_from(["public", "seed"]),
    st.sampled_from(["auto", "fixed"]),
    st.lists(st.integers(0, 10**6), max_size=10),
)
def test_round_trip_and_detection_any_chunking(items, layout, mode, cuts):
    kind_of = (lambda k: k) if layout == "public" else (lambda k: "")
    stream = b"".join(vr.encode_frame(f, t, k, layout) for f, t, k in items)
    # a frame is delivered once the bytes after it start a frame and no other alignment inside it parses
    # better, so the stream goes on with frames of its own (up to two frames of look-ahead, then one waiting)
    pad = b"".join(vr.encode_frame([1.0, 2.0, 3.0], i, "f", layout) for i in range(3))
    assume(not two_parses(layout, stream + pad))  # a stream that parses two ways from its start: documented
    dec = vr.VarienseDecoder("auto" if mode == "auto" else layout)
    got = feed_all(dec, stream + pad, cuts)
    assert dec.layout == layout
    assert got[: len(items)] == [vr.VarienseFrame(layout, kind_of(k), t, f) for f, t, k in items]
    assert (dec.frames_bad, dec.bytes_discarded) == (0, 0)
    assert len(got) * SIZE[layout] + dec.pending == len(stream + pad) and dec.pending >= SIZE[layout]


@FUZZ
@given(st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.floats(-1e6, 1e6)))
def test_float32_quantisation_is_exact(f):
    fr, *_ = vr.VarienseDecoder("public").feed(vr.encode_frame(f) + vr.encode_frame([0, 0, 0]))
    assert fr.force == tuple(vr.quantize_f32(v) for v in f)
    assert fr.force == struct.unpack(">3f", struct.pack(">3f", *f))


# Values and stamps whose bytes avoid 00, 0D and FF: start and end patterns then occur only where frames
# put them, which is what makes the bad-frame counts exact (documented limit of the protocol).
clean_byte = st.integers(1, 254).filter(lambda b: b != 0x0D)
clean_f32 = (
    st.tuples(*[clean_byte] * 4)
    .map(lambda b: struct.unpack(">f", bytes(b))[0])
    .filter(lambda v: v == v and abs(v) != float("inf"))
)
clean_ts = st.tuples(*[clean_byte] * 4).map(lambda b: int.from_bytes(bytes(b), "big"))
clean_item = st.tuples(st.tuples(clean_f32, clean_f32, clean_f32), clean_ts)


@FUZZ
@given(
    st.binary(max_size=60).map(lambda b: bytes(x for x in b if x not in (0x00, 0x0D))),
    st.sampled_from(["public", "seed"]),
    st.lists(
        st.tuples(clean_item, st.sampled_from(["good", "truncated", "bad_end"]), st.integers(1, 19)),
        max_size=8,
    ),
    st.lists(clean_item, min_size=2, max_size=3),
    st.lists(st.integers(0, 10**6), max_size=10),
)
def test_garbage_truncated_and_bad_frames(garbage, layout, items, tail, cuts):
    size = vr.PUBLIC_SIZE if layout == "public" else vr.SEED_SIZE
    min_candidate = 2 if layout == "public" else 1  # bytes needed to match the start pattern
    header = 3 if layout == "public" else 1  # bytes that tell a frame starts: 0D 14 f|r, or 00
    parts, expected, n_bad = [], [], 0
    prev_good = False
    for (f, t), kind, k in items:
        frame = vr.encode_frame(f, t, "f", layout)
        if kind == "good":
            parts.append(frame)
            expected.append(f)
        elif kind == "truncated":
            k = min(k, size - 1)
            parts.append(frame[:k])
            n_bad += k >= min_candidate
            if prev_good and k < header:
                # a good frame is delivered only when the bytes after it start a frame; a frame cut inside its
                # header does not, so the good frame before it is rejected as a candidate (one bad frame)
                expected.pop()
                n_bad += 1
        else:
            parts.append(frame[:-1] + b"\x7e")
            n_bad += 1
        prev_good = kind == "good"
    for f, t in tail:  # two good frames at the end so that auto mode can lock
        parts.append(vr.encode_frame(f, t, "f", layout))
        expected.append(f)
    stream = garbage + b"".join(parts)
    dec = vr.VarienseDecoder(layout)
    got = feed_all(dec, stream, cuts)
    # the last frame waits for the next one's start
    assert [g.force for g in got] == expected[:-1]
    assert dec.frames_bad == n_bad
    assert dec.bytes_discarded == len(stream) - size * len(expected)
    assert dec.pending == size
    # auto mode recovers the same frames from the first two back-to-back good ones on
    auto = vr.VarienseDecoder()
    got_auto = feed_all(auto, stream, cuts)
    assert auto.layout == layout
    assert [g.force for g in got_auto][-1:] == expected[-2:-1]


@FUZZ
@given(
    st.binary(max_size=300),
    st.sampled_from(["auto", "public", "seed"]),
    st.lists(st.integers(0, 10**6), max_size=8),
)
def test_arbitrary_bytes_never_raise(data, layout, cuts):
    dec = vr.VarienseDecoder(layout)
    got = feed_all(dec, data, cuts)
    ref = vr.VarienseDecoder(layout)
    # compared by repr: garbage can line up as a frame whose floats are NaN, and NaN != NaN
    assert repr(ref.feed(data)) == repr(got)
    assert (ref.frames_bad, ref.bytes_discarded, ref.layout) == (
        dec.frames_bad,
        dec.bytes_discarded,
        dec.layout,
    )
    size = {"public": 20, "seed": 18}
    assert sum(size[g.layout] for g in got) + dec.bytes_discarded + dec.pending == len(data)


def test_reset_returns_to_detection():
    dec = vr.VarienseDecoder()
    dec.feed(vr.encode_frame([1, 2, 3]) * 3)
    assert dec.layout == "public" and dec.frames_ok == 2 and dec.pending == vr.PUBLIC_SIZE
    dec.reset()
    assert dec.layout is None and dec.frames_ok == 0
    dec.feed(vr.encode_frame([1, 2, 3], layout="seed") * 2)
    assert dec.layout == "seed"
