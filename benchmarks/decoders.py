"""Decode cost per frame of the stream decoders the sensor readers run, as a reader feeds them: one frame per read.

Ordinary data (a sensor at rest with noise). Reports the median cost per frame in microseconds, the ratio to
``struct.unpack`` of the same frame (the least any decoder must do) and the share of a 1 kHz frame period (the
fastest rate a reader thread is sized for). Rounds of ``--frames`` frames, median over ``--rounds``.

Run: python benchmarks/decoders.py [--frames N] [--rounds R] [--json]
"""

from __future__ import annotations

import argparse
import json
import random
import statistics
import struct
import time

from powersteer.protocols import robotiq as rq
from powersteer.protocols import variense as vr

PERIOD_1KHZ_US = 1000.0


def variense_frames(layout: str, n: int) -> list[bytes]:
    rng = random.Random(0)
    ts = rng.randrange(0, 2**31)
    return [vr.encode_frame([0.3 + rng.gauss(0, 0.05), -0.4 + rng.gauss(0, 0.05), -2.2 + rng.gauss(0, 0.05)],
                            ts + 5 * i, "f", layout) for i in range(n)]  # type: ignore[arg-type]


def rtu_frames(n: int) -> list[bytes]:
    rng = random.Random(0)
    return [rq.encode_rtu_frame([rng.gauss(0, 2) for _ in range(3)] + [rng.gauss(0, 0.1) for _ in range(3)])
            for _ in range(n)]


def per_frame_us(make, frames: list[bytes], rounds: int) -> float:
    out = []
    for _ in range(rounds):
        dec = make()
        t0 = time.perf_counter()
        got = 0
        for f in frames:
            got += len(dec.feed(f))
        out.append((time.perf_counter() - t0) / len(frames) * 1e6)
        assert got >= len(frames) - 3, "the decoder lost frames of a clean stream"
    return statistics.median(out)


def unpack_us(fmt: str, frames: list[bytes], rounds: int) -> float:
    s = struct.Struct(fmt)
    out = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for f in frames:
            s.unpack(f)
        out.append((time.perf_counter() - t0) / len(frames) * 1e6)
    return statistics.median(out)


def main() -> None:
    ap = argparse.ArgumentParser(description="decode cost per frame of the stream decoders")
    ap.add_argument("--frames", type=int, default=5000, help="frames per round")
    ap.add_argument("--rounds", type=int, default=7, help="rounds (the median is reported)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()
    rows = {}
    for name, make, frames, fmt in (
        ("variense public", lambda: vr.VarienseDecoder("public"), variense_frames("public", args.frames), ">BBBIfffB"),
        ("variense seed", lambda: vr.VarienseDecoder("seed"), variense_frames("seed", args.frames), ">BIfffB"),
        ("robotiq rtu", rq.RtuStreamDecoder, rtu_frames(args.frames), "<2s6hH"),
    ):
        us = per_frame_us(make, frames, args.rounds)
        base = unpack_us(fmt, frames, args.rounds)
        rows[name] = {"us_per_frame": round(us, 2), "ratio_to_unpack": round(us / base, 1),
                      "share_of_1khz_period": round(us / PERIOD_1KHZ_US, 4)}
    if args.json:
        print(json.dumps(rows))
        return
    print(f"{'decoder':<18} {'us/frame':>9} {'x unpack':>9} {'of 1 kHz':>9}")
    for name, r in rows.items():
        print(f"{name:<18} {r['us_per_frame']:>9.2f} {r['ratio_to_unpack']:>9.1f} {r['share_of_1khz_period']:>9.2%}")


if __name__ == "__main__":
    main()
