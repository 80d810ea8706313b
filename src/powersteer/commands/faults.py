"""``powersteer faults``: the fault matrix (issue 8) on the twin and the emulated bench.

The table goes next to the run's output (``--runs DIR``, or a new folder ``powersteer-faults-*`` in the system's
temporary directory that is kept), as ``reliability.md``; the committed report ``docs/reliability.md`` is written
only when asked (``--out docs/reliability.md``), so a quick run never overwrites the full one."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from powersteer.commands._args import add_config_args
from powersteer.config import load_config


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("faults", help="inject every fault, measure detection, stop, peaks and the log",
                       description="Run the fault matrix: every fault on the twin (circles, palpation) and the "
                       "wire-level faults on the emulated bench, then write the table: reliability.md next to "
                       "the cases' logs (--runs DIR), or --out FILE; the committed report is written only with "
                       "--out docs/reliability.md.")
    p.add_argument("--quick", action="store_true", help="a small subset (one case per detection path)")
    p.add_argument("--json", action="store_true", help="print one JSON object per case on stdout")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="the Markdown table to write (default: reliability.md in the --runs folder); "
                   "--out docs/reliability.md regenerates the committed report; '-' writes none")
    p.add_argument("--runs", default=None, metavar="DIR", help="keep each case's log (and the table) here "
                   "(default: a new folder powersteer-faults-* in the system's temporary directory, kept; its "
                   "path is printed)")
    p.add_argument("--no-emulated", action="store_true", help="twin cases only (no emulated bench)")
    p.add_argument("--no-normal", action="store_true", help="skip the normal-operation runs (every twin scenario "
                   "without a fault: no fault test may trip)")
    p.add_argument("--fuzz-log", default=None, metavar="FILE",
                   help="the output of the long fuzz run (pytest --hypothesis-show-statistics --durations=0 with "
                   "POWERSTEER_FUZZ_EXAMPLES set): its per-test counts are stored in fuzz-long.json next to the "
                   "table and shown in it (without this option a stored fuzz-long.json is shown)")
    p.add_argument("--fuzz-examples", type=int, default=None, metavar="N",
                   help="the POWERSTEER_FUZZ_EXAMPLES of that run (recorded with the counts)")
    p.add_argument("--fuzz-note", default=None, metavar="TEXT",
                   help="a note shown under the fuzz table (what a failure was and what was fixed)")
    add_config_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from powersteer.analysis.fault_arm import run_arm_cases
    from powersteer.analysis.fault_breathing import run_breathing_cases
    from powersteer.analysis.fault_emulated import run_emulated_cases
    from powersteer.analysis.fault_grip import run_grip_cases
    from powersteer.analysis.fault_matrix import run_matrix, run_normal_operation
    from powersteer.analysis.fault_report import fuzz_summary, render_markdown
    from powersteer.hardware import RunSession

    cfg = load_config(args.config, args.overrides)

    def progress(text: str) -> None:
        print(f"powersteer faults: {text}", file=sys.stderr, flush=True)

    def emulated(cfg: Any, out: Path, **kw: Any) -> list[dict]:
        return run_emulated_cases(cfg, out, RunSession, **kw)

    runs = Path(args.runs) if args.runs is not None else Path(tempfile.mkdtemp(prefix="powersteer-faults-"))
    out = runs / "reliability.md" if args.out is None else (None if args.out == "-" else Path(args.out))
    progress(f"the cases' logs go to {runs}" + (f", the table to {out}" if out is not None else ""))
    try:
        rows = run_matrix(cfg, runs, quick=args.quick, progress=progress,
                          run_emulated=None if args.no_emulated else emulated, run_breathing=run_breathing_cases,
                          run_arm=run_arm_cases)
    except RuntimeError as exc:
        print(f"powersteer faults: {exc}", file=sys.stderr)
        return 1
    normal = None
    if not args.no_normal and not args.quick:
        try:
            normal = run_normal_operation(cfg, progress=progress)
        except RuntimeError as exc:
            print(f"powersteer faults: {exc}", file=sys.stderr)
            return 1
    grip = None
    if not args.quick:
        grip = run_grip_cases(cfg, runs, progress=progress)
    fuzz = None
    fuzz_json = out.parent / "fuzz-long.json" if out is not None else None
    if args.fuzz_log is not None:
        try:
            text = Path(args.fuzz_log).read_text(encoding="utf-8", errors="replace")
        except OSError as exc:
            print(f"powersteer faults: --fuzz-log {args.fuzz_log}: {exc}", file=sys.stderr)
            return 2
        fuzz = fuzz_summary(text, examples=args.fuzz_examples)
        fuzz["note"] = args.fuzz_note
        if not fuzz["tests"]:
            print(f"powersteer faults: --fuzz-log {args.fuzz_log}: no hypothesis statistics in it (run pytest "
                  "with --hypothesis-show-statistics)", file=sys.stderr)
            return 2
        if fuzz_json is not None:
            fuzz_json.parent.mkdir(parents=True, exist_ok=True)
            fuzz_json.write_text(json.dumps(fuzz, indent=1) + "\n", encoding="utf-8")
    elif fuzz_json is not None and fuzz_json.is_file():
        fuzz = json.loads(fuzz_json.read_text(encoding="utf-8"))
    if args.json:
        for r in rows:
            print(json.dumps(r))
    cmd = "powersteer faults" + (" --quick" if args.quick else "") + (" --no-emulated" if args.no_emulated else "") \
        + (" --no-normal" if args.no_normal else "") \
        + (f" --fuzz-log <output of the long fuzz run> --fuzz-examples {args.fuzz_examples}" if args.fuzz_log else "") \
        + (f" --out {args.out}" if args.out not in (None, "-") else "")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(render_markdown(rows, cfg, command=cmd, normal=normal, fuzz=fuzz, grip=grip), encoding="utf-8")
        print(f"powersteer faults: wrote {out}", file=sys.stderr)
    bad = [r for r in rows + (grip or []) if r["violations"]]
    for r in bad:
        print(f"powersteer faults: {r['case']}: " + "; ".join(r["violations"]), file=sys.stderr)
    false_alarms = [r for r in normal or () if r.get("faults") or r.get("error")]
    for r in false_alarms:
        print(f"powersteer faults: normal operation {r['scenario']}: {r.get('error') or r['faults']}", file=sys.stderr)
    print(f"powersteer faults: {len(rows)} cases, {len(bad)} with a violation", file=sys.stderr)
    return 0 if not bad and not false_alarms else 4
