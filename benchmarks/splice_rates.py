"""False frames per N cut frames on ordinary data, per Variense layout (issue 18's measure; no adversary).

Each trial: 8 frames of a sensor at rest (tests/splice_helpers.py ``ordinary_frames``), the third cut after a
random 1..size-1 bytes, fed in one piece. Counts the delivered frames equal to no frame sent, apart for the
streams that parse at two alignments before any cut (``two_parses``), and the good frames lost besides the cut
one. Runs whichever decoder is first on the path, so the same command measures a decoder before and after a
change.

Run: python benchmarks/splice_rates.py [--trials N] [--json]
"""

from __future__ import annotations

import argparse
import json
import random
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from splice_helpers import SIZE, ordinary_frames, splice_outcome, two_parses  # noqa: E402


def rates(layout: str, trials: int) -> dict:
    rng = random.Random(1)
    false = false_two = two = 0
    lost: dict[int, int] = {}
    for _ in range(trials):
        frames = ordinary_frames(rng, 8, layout)
        k = rng.randrange(1, SIZE[layout])
        f, n_lost, _ = splice_outcome(layout, frames, 2, k)
        if two_parses(layout, b"".join(frames)):
            two += 1
            false_two += f
        else:
            false += f
        lost[n_lost] = lost.get(n_lost, 0) + 1
    return {"truncations": trials, "false_frames": false, "two_parse_streams": two,
            "false_frames_in_two_parse_streams": false_two, "good_frames_lost_besides_the_cut_one": lost}


def main() -> None:
    ap = argparse.ArgumentParser(description="false frames per N cut frames, per Variense layout")
    ap.add_argument("--trials", type=int, default=100000, help="cut frames per layout")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()
    rows = {layout: rates(layout, args.trials) for layout in ("public", "seed")}
    if args.json:
        print(json.dumps(rows))
        return
    for layout, r in rows.items():
        print(f"{layout}: {r['false_frames']} false frames in {r['truncations']} cuts "
              f"({r['two_parse_streams']} streams parsing two ways: {r['false_frames_in_two_parse_streams']} false); "
              f"frames lost besides the cut one: {r['good_frames_lost_besides_the_cut_one']}")


if __name__ == "__main__":
    main()
