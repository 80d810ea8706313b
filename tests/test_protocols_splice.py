"""Frames cut short (bytes lost on the link) and spliced to what follows (issue 18, item 1).

A frame cut after ``k`` bytes is followed by whole frames, one of them adversarial (one byte set to any value at
any position); the cut frame's head and the next frame's bytes can look like one frame. A delivered frame must
equal, value for value, one of the frames actually sent (the cut frame's full bytes count: its values are
true), and no more than one whole frame besides the cut one may be lost.

- Variense (no checksum), both layouts: a deterministic exhaustive generator (every cut length, every position
  of the frame after the cut, every byte value; the committed run takes a subset of the values, the long run
  ``POWERSTEER_SPLICE_DRAWS=N`` every value over N draws of ordinary data) and a hypothesis test that also
  cuts the stream into arbitrary chunks (``POWERSTEER_FUZZ_EXAMPLES``). Ordinary data: a sensor at rest, a
  millisecond timestamp from anywhere in its range, forces of a few newtons with 0.05 N of noise; streams that
  parse at two alignments before any cut are set aside (``two_parses``: no decoder without a checksum can
  tell those apart; seed layout, while a timestamp's middle bytes read FF 00: 5 in 10^5 draws of ordinary
  data; a cut there can still deliver false frames, see ``VarienseDecoder``) and shown separately.
- Load cell (ASCII lines, no checksum): which joins can yield a plausible false count, exactly.
- Robotiq Modbus-RTU stream (CRC-16) and ASCII stream (brackets).
"""

from __future__ import annotations

import os
import random
import struct

import pytest
from hypothesis import HealthCheck, assume, given
from hypothesis import strategies as st

from fuzz_helpers import feed_all, fuzz_settings
from powersteer.protocols import loadcell as lc
from powersteer.protocols import robotiq as rq
from powersteer.protocols import variense as vr
from splice_helpers import (
    HEADER,
    SIZE,
    delivered_values,
    ordinary_frames,
    splice_outcome,
    two_parses,
    valid,
    wire_values,
)

FUZZ = fuzz_settings(HealthCheck.filter_too_much)
DRAWS = int(os.environ.get("POWERSTEER_SPLICE_DRAWS", "0"))  # long mode: every byte value over this many draws
# the committed run's byte values: the markers of both layouts, and a spread of the others
CI_VALUES = sorted({0x00, 0x0D, 0x14, 0x66, 0x72, 0xFF, 0x7F, 0x80} | set(range(1, 256, 41)))
N_FRAMES, CUT, ADV = 7, 2, 3  # frames sent, the one cut short, the adversarial one after it


def _draw(rng: random.Random, layout: str) -> list[bytes]:
    while True:
        frames = ordinary_frames(rng, N_FRAMES, layout)
        if not two_parses(layout, b"".join(frames)):
            return frames


def _exhaustive(layout: str, frames: list[bytes], values) -> tuple[int, int, int]:
    """(truncations, false frames, largest loss) over every cut length x position x value."""
    n = false = worst = 0
    for k in range(1, SIZE[layout]):
        for p in range(SIZE[layout]):
            for v in values:
                adv = bytearray(frames[ADV])
                adv[p] = v
                f, lost, _ = splice_outcome(layout, frames[:ADV] + [bytes(adv)] + frames[ADV + 1:], CUT, k)
                n += 1
                false += f
                worst = max(worst, lost)
    return n, false, worst


@pytest.mark.parametrize("layout", ["public", "seed"])
def test_variense_cut_then_adversarial_frame_exhaustive(layout):
    rng = random.Random({"public": 18, "seed": 81}[layout])
    draws = DRAWS or 1
    values = range(256) if DRAWS else CI_VALUES
    total = false = worst = 0
    for _ in range(draws):
        n, f, w = _exhaustive(layout, _draw(rng, layout), values)
        total, false, worst = total + n, false + f, max(worst, w)
    print(f"\n{layout}: {total} truncations, {false} false frames, largest loss besides the cut frame {worst}")
    assert total == draws * (SIZE[layout] - 1) * SIZE[layout] * len(values)
    assert false == 0
    assert worst <= 1


@pytest.mark.parametrize("layout", ["public", "seed"])
def test_variense_before_the_fix_a_splice_was_delivered(layout):
    """The issue's case: the frame after the cut has FF where the cut frame's end belongs. Today's decoder
    delivers no false frame and still delivers the frame after the cut."""
    rng = random.Random(7)
    frames = _draw(rng, layout)
    s = SIZE[layout]
    k = s - 1 - 8  # the byte at offset 8 of the next frame lands on the cut frame's end marker
    adv = bytearray(frames[ADV])
    adv[8] = 0xFF
    frames[ADV] = bytes(adv)
    spliced = frames[CUT][:k] + frames[ADV][: s - k]
    assert valid(layout, spliced)  # what a decoder that checks only the markers accepts
    false, lost, got = splice_outcome(layout, frames, CUT, k)
    assert false == 0 and lost <= 1
    assert wire_values(layout, frames[ADV]) in delivered_values(got)


@pytest.mark.parametrize("layout", ["public", "seed"])
def test_variense_clean_stream_with_an_adversarial_frame_loses_nothing(layout):
    """No cut: one frame with any byte value at any position (still a valid frame, or garbage when the value
    breaks a marker). Nothing false; every valid frame but the last (waiting for the next start) is delivered;
    a frame made invalid costs at most the frame before it as well (it no longer starts a frame)."""
    rng = random.Random({"public": 5, "seed": 6}[layout])
    frames = _draw(rng, layout)
    for p in range(SIZE[layout]):
        for v in CI_VALUES:
            adv = bytearray(frames[ADV])
            adv[p] = v
            fr = frames[:ADV] + [bytes(adv)] + frames[ADV + 1:]
            false, lost, _ = splice_outcome(layout, fr, cut_index=-1, k=0)
            assert false == 0
            assert lost == 0 or (not valid(layout, bytes(adv)) and lost <= 1 and p < HEADER[layout])


f_plausible = st.floats(-50.0, 50.0, width=32)


@pytest.mark.parametrize("layout", ["public", "seed"])
@FUZZ
@given(seed=st.integers(0, 2**32 - 1), cut=st.integers(1, 4), k=st.integers(1, 19),
       adv=st.lists(st.tuples(st.integers(1, 2), st.integers(0, 19), st.integers(0, 255)), max_size=2),
       cuts=st.lists(st.integers(0, 10**6), max_size=8))
def test_variense_cut_then_adversarial_frames_any_chunking(layout, seed, cut, k, adv, cuts):
    s = SIZE[layout]
    frames = ordinary_frames(random.Random(seed), N_FRAMES + 1, layout)
    assume(not two_parses(layout, b"".join(frames)))
    k = 1 + (k - 1) % (s - 1)
    for after, p, v in adv:  # one or two bytes of the next two frames set to anything
        f = bytearray(frames[cut + after])
        f[p % s] = v
        frames[cut + after] = bytes(f)
    false, lost, got = splice_outcome(layout, frames, cut, k, feed=lambda d, data: feed_all(d, data, cuts))
    _, _, whole = splice_outcome(layout, frames, cut, k)
    assert delivered_values(got) == delivered_values(whole)  # whatever the chunking
    assert false == 0
    # the cut frame, plus at most one more (the frame before it, or after it); two bytes of damage may cost two
    assert lost <= max(1, len({a for a, p, v in adv if not valid(layout, frames[cut + a])}) + 1)


@pytest.mark.parametrize("layout", ["public", "seed"])
def test_variense_latency_is_one_frame(layout):
    """Fed frame by frame, each feed returns the frame before it: the hold is one frame period."""
    frames = _draw(random.Random(3), layout)
    dec = vr.VarienseDecoder(layout)
    outs = [delivered_values(dec.feed(f)) for f in frames]
    assert outs[0] == []
    assert outs[1:] == [[wire_values(layout, f)] for f in frames[:-1]]
    assert dec.pending == SIZE[layout]


def test_variense_two_parse_stream_in_sync_keeps_its_alignment():
    """A seed-layout stream whose timestamp's middle bytes read FF 00 also parses 3 bytes later (documented
    limit). A decoder in sync keeps the frames' own alignment: nothing lost, nothing false."""
    ts0 = 0x12FF0000
    frames = [vr.encode_frame([0.1 * i, -2.2, 1.0], ts0 + 20 * i, layout="seed") for i in range(10)]
    lead = [vr.encode_frame([0.1, -2.2, 1.0], 0x12FE0000 + 20 * i, layout="seed") for i in range(3)]
    assert two_parses("seed", b"".join(frames)) and not two_parses("seed", b"".join(lead))
    dec = vr.VarienseDecoder("seed")
    got = delivered_values(dec.feed(b"".join(lead + frames)))
    sent = [wire_values("seed", f) for f in lead + frames]
    # the last frames wait while the other alignment still passes its checks (two frames of look-ahead)
    assert got == sent[: len(got)] and len(got) >= len(sent) - 3 and dec.frames_bad == 0


# --------------------------------------------------------------------------------------------
# load cell: a line cut short and joined to the next
# --------------------------------------------------------------------------------------------
def _joined_counts(a: int, b: int) -> list[tuple[int, list]]:
    """Line ``a`` cut to each of its lengths (at least one byte kept, its newline lost), then line ``b`` and a
    third line: [(bytes kept, counts delivered)]."""
    la, lb = lc.encode_line(a), lc.encode_line(b)
    out = []
    for j in range(1, len(la) - 1 + 1):
        dec = lc.LoadcellDecoder()
        out.append((j, [f.count for f in dec.feed(lc.encode_line(500) + la[:j] + lb + lc.encode_line(400))]))
    return out


def test_loadcell_joined_line_is_false_only_when_the_next_line_reads_under_100():
    """A cut line's digits joined to the next line's digits form one number; with a 10-bit ADC (0..1023) it is in
    range only when the next line has at most two digits: a head of j >= 1 digits (no leading zero) and a next
    line of n digits give at least 10^n, and n = 3 gives at least 1100. So every false count (a number equal to
    no line sent) comes with a next line under 100 counts, which at the default calibration is a force above
    20 N (offset 512 counts, 0.0488 N per count): beyond safety.probe_force_limit_n, where the true readings
    around it trip the limit. Structurally the joined bytes are a genuine line's bytes: no decoder can reject
    them, so the decoder is unchanged; this test pins exactly when it happens."""
    false_next = set()
    n_false = n_cases = 0
    for a in range(0, 1024, 3):
        for b in range(0, 1024, 5):
            for j, counts in _joined_counts(a, b):
                n_cases += 1
                sent = {500, a, b, 400}
                bad = [c for c in counts if c not in sent]
                if bad:
                    n_false += 1
                    false_next.add(b)
                    head = lc.encode_line(a)[:j]
                    assert head.isdigit() and bad == [int(head + str(b).encode())]
                # the lines before and after are never lost
                assert counts[0] == 500 and counts[-1] == 400
    assert n_false > 0 and max(false_next) < 100
    # readings of three or four digits on both sides: never a false count
    for a in range(100, 1024, 7):
        for b in range(100, 1024, 11):
            for _, counts in _joined_counts(a, b):
                assert set(counts) <= {500, a, b, 400}


# --------------------------------------------------------------------------------------------
# Robotiq Modbus-RTU stream (CRC-16) and ASCII stream
# --------------------------------------------------------------------------------------------
def _rtu_frames(rng: random.Random, n: int) -> list[bytes]:
    base = [rng.uniform(-30, 30) for _ in range(3)] + [rng.uniform(-2, 2) for _ in range(3)]
    return [rq.encode_rtu_frame([b + rng.gauss(0, 0.2) for b in base]) for _ in range(n)]


def _rtu_outcome(frames: list[bytes], cut: int, k: int) -> tuple[int, int]:
    stream = b"".join(f if i != cut else f[:k] for i, f in enumerate(frames))
    got = [g.raw for g in rq.RtuStreamDecoder().feed(stream)]
    whole = [struct.unpack("<6h", f[2:14]) for f in frames if rq.check_crc(f) and f[:2] == rq.STREAM_HEADER]
    false = sum(1 for g in got if g not in whole)
    lost = sum(1 for i, f in enumerate(frames) if i != cut and rq.check_crc(f) and f[:2] == rq.STREAM_HEADER
               and struct.unpack("<6h", f[2:14]) not in got)
    return false, lost


def test_rtu_cut_then_adversarial_whole_frame_never_false():
    """A frame cut after k = 2..15 bytes (its header kept) and a whole frame after it whose data bytes take every
    value at every position (the CRC written for them: a frame the sensor could send). A splice passes the
    CRC-16 by chance with probability 2^-16 per window (a 16-bit check: one in 65536 of the windows that are not
    a frame carry a matching CRC, and for cuts of 14 and 15 bytes the splice differs from the cut frame by a
    burst of at most 16 bits, which the CRC always detects); the whole frame's header then lies inside the
    splice, and a good frame starting inside a candidate wins, so no splice is delivered at all. The cut frame
    is the only loss."""
    rng = random.Random(11)
    frames = _rtu_frames(rng, 6)
    n = 0
    for k in range(2, rq.STREAM_FRAME_SIZE):
        for p in range(2, 14):
            for v in range(0, 256, 1 if DRAWS else 17):
                body = bytearray(frames[3][:14])
                body[p] = v
                fr = frames[:3] + [rq.append_crc(bytes(body))] + frames[4:]
                assert _rtu_outcome(fr, 2, k) == (0, 0)
                n += 1
    assert n == 14 * 12 * len(range(0, 256, 1 if DRAWS else 17))


def test_rtu_splice_that_passes_the_crc_is_rejected():
    """A splice found by search (one in about 65536 whole frames after a 6-byte cut passes the CRC): the decoder
    before this fix delivered Fz = 200.00 N (the header 20 4E read as data) and lost the frame after the cut."""
    x = rq.encode_rtu_frame([1.5, -2.25, 30.0, 0.1, -0.2, 0.05])
    y = rq.encode_rtu_frame([-21.48, 1.59, 22.31, 0.193, 0.259, -0.217])
    z = rq.encode_rtu_frame([0.0] * 6)
    assert rq.check_crc(x[:6] + y[:10])  # the splice's CRC matches
    got = [g.raw for g in rq.RtuStreamDecoder().feed(x + x[:6] + y + z)]
    assert got == [(150, -225, 3000, 100, -200, 50), (-2148, 159, 2231, 193, 259, -217), (0,) * 6]


def test_rtu_cut_then_garbage_false_accepts_within_the_crc_bound():
    """When what follows the cut is not a whole frame (the adversarial byte breaks its header or CRC), nothing
    inside the splice can refute it and the CRC alone decides: a window that is not a frame passes with
    probability 2^-16. Over the windows tried the false-accept count stays within that bound (mean N / 65536;
    the assertion allows five times it plus three)."""
    rng = random.Random(12)
    frames = _rtu_frames(rng, 6)
    n = false = 0
    for k in range(2, rq.STREAM_FRAME_SIZE):
        for p in range(16):
            for v in range(0, 256, 1 if DRAWS else 9):
                f = bytearray(frames[3])
                f[p] = v
                if rq.check_crc(bytes(f)) and f[:2] == rq.STREAM_HEADER:
                    continue
                fr = frames[:3] + [bytes(f)] + frames[4:]
                false += _rtu_outcome(fr, 2, k)[0]
                n += 1
    print(f"\nRTU cut then garbage: {n} windows, {false} false accepts (bound {n / 65536:.2f} expected)")
    assert n > (50000 if DRAWS else 5000)
    assert false <= 5 * n / 65536 + 3


@FUZZ
@given(st.lists(st.tuples(*[st.floats(-300, 300)] * 3, *[st.floats(-30, 30)] * 3), min_size=3, max_size=6),
       st.integers(0, 5), st.integers(1, 60), st.lists(st.integers(0, 10**6), max_size=6))
def test_ascii_cut_then_whole_frames_never_false(wrenches, cut, k, cuts):
    """The ASCII stream needs no checksum for this: a frame cut short lost its ')' and the next frame starts
    with '(', so the cut candidate always ends as a truncated tuple."""
    frames = [rq.encode_ascii_frame(w, b"\r\n") for w in wrenches]
    cut %= len(frames)
    k = 1 + k % (len(frames[cut].rstrip()) - 1)
    stream = b"".join(f if i != cut else f[:k] for i, f in enumerate(frames))
    got = [g.wrench for g in feed_all(rq.AsciiStreamDecoder(), stream, cuts)]
    assert got == [rq.quantize_ascii(w) for i, w in enumerate(wrenches) if i != cut]
