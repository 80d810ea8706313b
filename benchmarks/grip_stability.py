"""Stiff grips on the twin: the grip stabilizer's detection and recovery (issue 19, item 3).

For each hand stiffness of ``--stiffness`` (default 4500-20000 N/m) and seed of ``--seeds``, one ``stiff-grip``
run (the 20 cm stroke along +x with that hand stiffness) with the default configuration, and one with
``grip.enabled = false`` (the loop as it was). Per run, from the log (the twin's truth judges;
``powersteer.analysis.fault_grip.grip_figures``, as the fault matrix's stiff-grip rows):

* ``onset_s``: the oscillation's onset, the first instant the robot feeds power into the hand beyond
  ``GRIP_ONSET_W`` (true hand force · measured TCP velocity < -0.5 W; normal guiding never does);
* ``detect_s``: the first command with the reason ``oscillation`` (``detect_delay_ms`` = detect - onset);
* ``max_speed_after_mps``, ``capped_after``: the largest commanded speed and the speed-capped cycles after it;
* ``ptp_after_1s_n``: the peak-to-peak of the oscillation (true hand force along the stroke, band-passed to
  ``GRIP_BAND_HZ`` = 2-10 Hz, zero phase) from 1 s after the detection to the end (a 1.5-8 Hz band gave 1.9-2.1 N
  at 13500-20000 N/m: the stroke's own 60-80 N force leaks into it), the hand's release at the stroke's end left
  out: ``release_s`` (the force falls below half its running maximum), the stretch before it filtered up to the
  plateau's end and the one from 0.5 s after it (``GRIP_RELEASE_SETTLE_S``) filtered on its own. A stiff hand
  saturated at 80 N that lets go when the tool reaches it is an 80 N step, which the band-pass would read as 60 N;
  ``release_undershoot_n`` is the most negative force in that 0.5 s (the tool pushing back into the let-go hand);
* ``stroke_error_mm``: how far the TCP ended from where the hand took it (the start plus the stroke's length);
* ``bench_ptp_n``: the bench's stability criterion (peak-to-peak of |true hand force| in the last second).

Times are seconds from arming. Acceptance: detect_delay_ms <= 300, no speed cap after the detection,
ptp_after_1s_n < 2, stroke_error_mm <= 10. Run: python benchmarks/grip_stability.py [--json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from powersteer.analysis.fault_grip import grip_acceptance, grip_figures
from powersteer.config import load_config
from powersteer.record import read_log
from powersteer.sim import run_sim


def run(stiffness: float, seed: int, enabled: bool, out: Path) -> dict:
    cfg = load_config(overrides=[f"twin.scenario.stiff_grip_stiffness_n_per_m={stiffness}",
                                 f"grip.enabled={'true' if enabled else 'false'}"])
    d = out / f"k{int(stiffness)}-s{seed}-{'on' if enabled else 'off'}"
    run_sim(cfg, "stiff-grip", seed=seed, out_dir=d, plots=False, snapshot=False)
    row = grip_figures(read_log(d / "log.mcap"), cfg.twin.scenario.stroke_length_m, cfg.safety.max_linear_speed_mps)
    return {"stiffness_n_per_m": stiffness, "seed": seed, "grip": enabled, **row}


def accept(row: dict) -> bool:
    return not grip_acceptance(row)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stiffness", type=float, nargs="+", default=[4500.0, 6000.0, 9000.0, 13500.0, 20000.0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--no-baseline", action="store_true", help="skip the runs with grip.enabled = false")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--out", default=None, metavar="FILE", help="write the table as markdown (only when asked)")
    ap.add_argument("--from-json", default=None, metavar="FILE", help="render the rows of an earlier --json run")
    a = ap.parse_args()
    if a.from_json:
        rows = json.loads(Path(a.from_json).read_text())
        for r in rows:
            if r["grip"]:
                r["accepted"] = accept(r)
        if a.out:
            Path(a.out).write_text(markdown(rows, "python benchmarks/grip_stability.py --json > rows.json; "
                                            f"python benchmarks/grip_stability.py --from-json rows.json --out {a.out}"))
        return
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in a.stiffness:
            for s in a.seeds:
                for en in ((True,) if a.no_baseline else (True, False)):
                    r = run(k, s, en, Path(tmp))
                    if en:
                        r["accepted"] = bool(accept(r))
                    rows.append(r)
                    if not a.json:
                        print(json.dumps({k2: (round(v, 4) if isinstance(v, float) else v) for k2, v in r.items()}),
                              flush=True)
    if a.json:
        print(json.dumps(rows))
    if a.out:
        Path(a.out).write_text(markdown(rows, "python benchmarks/grip_stability.py --out " + a.out))


def _n(x: float | None, nd: int = 1, scale: float = 1.0) -> str:
    return "—" if x is None else f"{x * scale:.{nd}f}"


def markdown(rows: list[dict], command: str) -> str:
    on = [r for r in rows if r["grip"]]
    off = {(r["stiffness_n_per_m"], r["seed"]): r for r in rows if not r["grip"]}
    lines = ["# Stiff grips: the grip stabilizer (issue 19)", "",
             f"Generated by `{command}` (do not edit by hand). `stiff-grip` (the 20 cm stroke) with a tense hand, "
             "the default configuration; `without` = the same run with `grip.enabled = false`. Times from arming; "
             "the twin's truth judges (`powersteer.analysis.fault_grip.grip_figures`). Bounds: detected within "
             "300 ms of the onset, no speed cap after the detection, below 2 N peak-to-peak (2-10 Hz) from 1 s "
             "after it, the stroke within 10 mm. The peak-to-peak leaves out the hand's release at the stroke's end "
             "(`release s`: the hand force falls below half its running maximum) and the 0.5 s after it: a stiff "
             "hand let go is a step, not an oscillation; `undershoot N` is the most negative hand force in those "
             "0.5 s (the tool pushing back into the hand as it stops).", "",
             "| N/m | seed | onset s | detected s | delay ms | max speed after mm/s | capped after | ptp 1 s after N "
             "| release s | undershoot N | stroke error mm | hand force peak N "
             "| without: stroke error mm, last-second ptp N | bounds |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in on:
        o = off.get((r["stiffness_n_per_m"], r["seed"]))
        lines.append("| " + " | ".join([
            f"{r['stiffness_n_per_m']:g}", str(r["seed"]), _n(r["onset_s"], 3), _n(r["detect_s"], 3),
            _n(r["detect_delay_ms"], 0), _n(r["max_speed_after_mps"], 0, 1e3), str(r["capped_after"]),
            _n(r["ptp_after_1s_n"], 2), _n(r.get("release_s"), 3), _n(r.get("release_undershoot_n"), 1),
            _n(r["stroke_error_mm"], 2), _n(r["hand_force_peak_n"], 1),
            (f"{o['stroke_error_mm']:.1f}, {o['bench_ptp_n']:.1f}" if o else "—"),
            "ok" if r["accepted"] else "**no**"]) + " |")
    n_ok = sum(r["accepted"] for r in on)
    lines += ["", f"{n_ok} of {len(on)} runs meet every bound. A stiffness that does not oscillate (no onset) is "
              "left untouched (no detection).", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
