"""What the splice tests share: ordinary Variense frames, frame validity read from the documentation (not from the
decoder), a stream's second parse, and the comparison of delivered frames with the frames sent."""

from __future__ import annotations

import random
import struct

from powersteer.protocols import variense as vr

SIZE = {"public": 20, "seed": 18}
HEADER = {"public": 3, "seed": 1}  # bytes that say a frame starts: 0D 14 f|r, or 00


def valid(layout: str, w: bytes) -> bool:
    """A whole frame by the wire format (protocol notes, section 3): start, size and type, end marker."""
    if layout == "public":
        return len(w) == 20 and w[0] == 0x0D and w[1] == 0x14 and w[2] in (0x66, 0x72) and w[19] == 0xFF
    return len(w) == 18 and w[0] == 0x00 and w[17] == 0xFF


def two_parses(layout: str, data: bytes) -> bool:
    """True when ``data`` (a stream of whole frames from offset 0) also holds two valid frames back to back at an
    alignment other than the frames' own: such a stream parses two ways, which no decoder of a layout without a
    checksum can settle (seed layout: e.g. while a timestamp's middle bytes read ``FF 00``)."""
    s = SIZE[layout]
    return any(q % s and valid(layout, data[q:q + s]) and valid(layout, data[q + s:q + 2 * s])
               for q in range(len(data) - 2 * s + 1))


def wire_values(layout: str, frame: bytes) -> tuple:
    """What a whole frame carries, read with struct from the documented layout (kind, timestamp, Fx, Fy, Fz);
    floats by repr so that NaN compares equal to itself."""
    if layout == "public":
        _, _, t, ts, fx, fy, fz, _ = struct.unpack(">BBBIfffB", frame)
        return (chr(t), ts, repr((fx, fy, fz)))
    _, ts, fx, fy, fz, _ = struct.unpack(">BIfffB", frame)
    return ("", ts, repr((fx, fy, fz)))


def delivered_values(got: list[vr.VarienseFrame]) -> list[tuple]:
    return [(g.kind, g.timestamp, repr(g.force)) for g in got]


def ordinary_frames(rng: random.Random, n: int, layout: str, rate_hz: float = 50.0) -> list[bytes]:
    """``n`` frames as a sensor at rest sends them: a millisecond timestamp counting from anywhere in its range,
    forces of a few newtons with 0.05 N of noise."""
    ts = rng.randrange(0, 2**32)
    base = [rng.uniform(-5.0, 5.0), rng.uniform(-5.0, 5.0), rng.uniform(-20.0, 5.0)]
    return [vr.encode_frame([b + rng.gauss(0.0, 0.05) for b in base], (ts + round(i * 1000 / rate_hz)) % 2**32,
                            "f", layout)  # type: ignore[arg-type]
            for i in range(n)]


def splice_outcome(layout: str, frames: list[bytes], cut_index: int, k: int, dec_factory=None, feed=None):
    """Feed ``frames`` with ``frames[cut_index]`` cut to its first ``k`` bytes. Returns (false, lost, got):
    ``false`` = delivered frames equal to no whole frame sent (the cut one's full bytes count as sent: its values
    are true ones), ``lost`` = whole valid frames sent, other than the cut one and the last one (which waits for
    the next frame's start), that were not delivered."""
    stream = b"".join(f if i != cut_index else f[:k] for i, f in enumerate(frames))
    dec = (dec_factory or (lambda: vr.VarienseDecoder(layout)))()
    got = dec.feed(stream) if feed is None else feed(dec, stream)
    sent = {wire_values(layout, f) for f in frames if valid(layout, f)}
    vals = delivered_values(got)
    false = sum(1 for v in vals if v not in sent)
    expect = [wire_values(layout, f) for i, f in enumerate(frames[:-1]) if i != cut_index and valid(layout, f)]
    lost = sum(1 for v in expect if v not in vals)
    return false, lost, got
