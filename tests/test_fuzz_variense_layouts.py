"""Fuzzing the Variense decoder per frame layout (issue 8: "Variense both layouts"), so the long mode gives each
layout its own budget: a fixed-layout decoder fed good frames of that layout mixed with arbitrary bytes, cut at
arbitrary points, never raises, decodes the same frames as one unbroken feed, and accounts for every byte.
``POWERSTEER_FUZZ_EXAMPLES`` sets the budget per layout (long mode: 100000)."""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from powersteer.protocols import variense as vr
from splice_helpers import two_parses

FUZZ = settings(max_examples=int(os.environ.get("POWERSTEER_FUZZ_EXAMPLES", "200")), deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much])

f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
frame_spec = st.tuples(st.tuples(f32, f32, f32), st.integers(0, 2**32 - 1))
items_st = st.lists(st.one_of(st.binary(max_size=40), frame_spec), max_size=10)
cuts_st = st.lists(st.integers(0, 10**6), max_size=8)
SIZE = {"public": vr.PUBLIC_SIZE, "seed": vr.SEED_SIZE}


def _chunked(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    return [data[a:b] for a, b in zip(points, points[1:], strict=False)]


@pytest.mark.parametrize("layout", ["public", "seed"])
@FUZZ
@given(items=items_st, cuts=cuts_st)
def test_layout_stream_of_frames_and_garbage_never_raises(layout, items, cuts):
    parts = [x if isinstance(x, bytes) else vr.encode_frame(x[0], x[1], layout=layout) for x in items]
    data = b"".join(parts)
    dec = vr.VarienseDecoder(layout)
    got = [f for c in _chunked(data, cuts) for f in dec.feed(c)]
    ref = vr.VarienseDecoder(layout)
    # compared by repr: garbage can line up as a frame (the seed layout has no checksum) whose floats are NaN,
    # which the safety supervisor's NaN check stops, and NaN != NaN
    assert repr(ref.feed(data)) == repr(got)
    assert (ref.frames_bad, ref.bytes_discarded, ref.pending) == (dec.frames_bad, dec.bytes_discarded, dec.pending)
    assert all(g.layout == layout for g in got)
    # every byte is a decoded frame, discarded, or still pending
    assert len(got) * SIZE[layout] + dec.bytes_discarded + dec.pending == len(data)
    # a stream of frames alone (one parse: see splice_helpers.two_parses) loses none: each is delivered once the
    # next one starts (or, while another alignment inside it passes its first checks, up to two frames later)
    n_frames = sum(1 for x in items if not isinstance(x, bytes))
    if n_frames and all(not isinstance(x, bytes) for x in items) and not two_parses(layout, data):
        assert n_frames - 3 <= len(got) <= n_frames - 1 and dec.frames_bad == 0
        assert dec.pending == (n_frames - len(got)) * SIZE[layout]
