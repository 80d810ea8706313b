"""Arduino load-cell lines: counts, partial lines, garbage, out-of-range numbers."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzz_helpers import feed_all, fuzz_settings
from powersteer.protocols import loadcell as lc

FUZZ = fuzz_settings()


def fed_counts(dec, data, cuts):
    return [f.count for f in feed_all(dec, data, cuts)]


def test_every_count_round_trips():
    stream = b"".join(lc.encode_line(i) for i in range(1024))
    assert stream.startswith(b"0\r\n1\r\n") and lc.encode_line(512) == b"512\r\n"
    dec = lc.LoadcellDecoder()
    assert fed_counts(dec, stream, list(range(0, len(stream), 7))) == list(range(1024))
    assert (dec.frames_bad, dec.bytes_discarded, dec.pending) == (0, 0, 0)


def test_volts():
    assert lc.counts_to_volts(1023, 5.0) == 5.0
    assert lc.counts_to_volts(512, 5.0) == pytest.approx(2.5024437927663734, abs=1e-15)
    with pytest.raises(ValueError):
        lc.encode_line(1024)


@pytest.mark.parametrize("bad", [b"1024", b"-1", b"51 2", b"abc", b"5.0", b"\xff\xfe", b"99999999999"])
def test_bad_lines_are_counted(bad):
    dec = lc.LoadcellDecoder()
    got = fed_counts(dec, b"7\r\n" + bad + b"\r\n" + b" 8 \n\r\n", [])
    assert got == [7, 8]
    assert dec.frames_bad == 1 and dec.bytes_discarded == len(bad) + 2


def test_overlong_line_and_skip_first():
    dec = lc.LoadcellDecoder(max_line=8)
    assert fed_counts(dec, b"1" * 20 + b"3\r\n4\r\n", [5, 13]) == [4]
    assert dec.frames_bad == 1 and dec.bytes_discarded == 23
    dec = lc.LoadcellDecoder(skip_first_line=True)
    assert fed_counts(dec, b"12\r\n512\r\n", []) == [512]  # "12" may be the tail of "1012"
    assert dec.frames_bad == 0 and dec.bytes_discarded == 4


@FUZZ
@given(
    st.binary(min_size=1, max_size=40).map(lambda b: b.replace(b"\n", b"") + b"#"),
    st.lists(st.integers(0, 1023), min_size=1, max_size=10),
    st.lists(st.integers(0, 10**6), max_size=10),
)
def test_garbage_costs_exactly_one_line(garbage, counts, cuts):
    # garbage without a newline joins the first line, which is then one bad frame; the rest is recovered
    stream = garbage + b"".join(lc.encode_line(c) for c in counts)
    dec = lc.LoadcellDecoder()
    assert fed_counts(dec, stream, cuts) == counts[1:]
    assert dec.frames_bad == 1
    assert dec.bytes_discarded == len(garbage) + len(lc.encode_line(counts[0]))


@FUZZ
@given(st.binary(max_size=300), st.lists(st.integers(0, 10**6), max_size=8))
def test_arbitrary_bytes_never_raise(data, cuts):
    dec = lc.LoadcellDecoder()
    got = fed_counts(dec, data, cuts)
    ref = lc.LoadcellDecoder()
    assert [f.count for f in ref.feed(data)] == got
    assert (ref.frames_bad, ref.bytes_discarded) == (dec.frames_bad, dec.bytes_discarded)
    assert all(0 <= c <= 1023 for c in got) and dec.frames_ok == len(got)
