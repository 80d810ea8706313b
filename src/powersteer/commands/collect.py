"""``powersteer collect probe-pairs`` and ``powersteer probe-correction fit|drift`` (SPEC §4, issue 7).

    powersteer collect probe-pairs --sim [--samples 6600] [--day N] [--seed S] [--out day0.npz]
    powersteer collect probe-pairs --robot HOST [--wrist SPEC] [--probe SPEC] [--samples 6600] [--out day0.npz]
    powersteer probe-correction fit --pairs day0.npz [--method linear_hysteresis|network] --out corr.npz
    powersteer probe-correction drift --day0 day0.npz --day1 day1.npz [--out DIR]
    powersteer sim --scenario palpation --set twin.probe.mode=compliant --set probe_correction.file=corr.npz
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from powersteer.config import load_config


def register(sub: argparse._SubParsersAction) -> None:
    from powersteer.commands._args import add_config_args

    p = sub.add_parser("collect", help="record calibration data")
    what = p.add_subparsers(dest="what", required=True)
    pp = what.add_parser("probe-pairs", help="paired (probe reading, true probe force) samples while the probe "
                                             "is pressed in varied directions, hand off the tool")
    where = pp.add_mutually_exclusive_group()
    where.add_argument("--sim", action="store_true", help="on the digital twin (the default)")
    where.add_argument("--robot", default=None, metavar="HOST",
                       help="on real (or emulated) hardware at this UR controller: the robot holds still (zero "
                            "speedL), you press the probe's tip with the hand off the tool, the wrist sensor is "
                            "the reference")
    pp.add_argument("--wrist", default=None, metavar="SPEC",
                    help="--robot: robotiq-tcp:HOST[:PORT] | robotiq-serial:DEV (default: robotiq-tcp:<robot>:63351)")
    pp.add_argument("--probe", default="variense", metavar="SPEC",
                    help="--robot: variense:DEV | loadcell:DEV (default: variense on devices.variense_port)")
    pp.add_argument("--log-dir", default=None, metavar="DIR",
                    help="--robot: the session's log folder (default runs/<time>-probe-pairs/)")
    pp.add_argument("--samples", type=int, default=None, help="pairs to record (default "
                                                              "probe_correction.collect.samples = 6600)")
    pp.add_argument("--day", type=int, default=None, help="twin: the housing's characterisation of day N "
                                                          "(twin.probe.compliant.day); --robot: the day's label "
                                                          "stored with the pairs")
    pp.add_argument("--seed", type=int, default=0, help="twin: sensor-noise and press-sequence seed")
    pp.add_argument("--housing", choices=("compliant", "healthy"), default="compliant",
                    help="twin: the probe sensor's housing (default compliant)")
    pp.add_argument("--out", default="probe_pairs.npz", metavar="FILE.npz", help="output file")
    add_config_args(pp)
    pp.set_defaults(func=run_collect)

    c = sub.add_parser("probe-correction", help="fit and test probe-force corrections")
    act = c.add_subparsers(dest="action", required=True)
    f = act.add_parser("fit", help="fit a correction on paired data and save it (.npz)")
    f.add_argument("--pairs", required=True, metavar="FILE.npz", help="from 'powersteer collect probe-pairs'")
    f.add_argument("--method", choices=("linear_hysteresis", "network"), default=None,
                   help="default probe_correction.method")
    f.add_argument("--target", choices=("truth", "reference"), default=None,
                   help="learn the twin's true force or the wrist reference (default: truth if present)")
    f.add_argument("--out", default="probe_correction.npz", metavar="FILE.npz", help="output file")
    f.add_argument("--plots", default=None, metavar="DIR", help="also write the regression plot here")
    add_config_args(f)
    f.set_defaults(func=run_fit)
    d = act.add_parser("drift", help="same-day vs next-day errors of the seed's networks and the linear "
                                     "calibration with online re-fit; plots and both corrections")
    d.add_argument("--day0", required=True, metavar="FILE.npz")
    d.add_argument("--day1", required=True, metavar="FILE.npz")
    d.add_argument("--target", choices=("truth", "reference"), default="truth")
    d.add_argument("--out", default="probe_drift", metavar="DIR", help="output folder")
    add_config_args(d)
    d.set_defaults(func=run_drift)


def run_collect(args: argparse.Namespace) -> int:
    from powersteer.correction.data import collect_on_twin, save_pairs

    cfg = load_config(args.config, args.overrides)
    if args.samples is not None and args.samples < 1:
        print(f"powersteer collect probe-pairs: --samples must be positive, got {args.samples}", file=sys.stderr)
        return 2
    if args.day is not None and args.day < 0:
        print(f"powersteer collect probe-pairs: --day must be >= 0, got {args.day}", file=sys.stderr)
        return 2
    out = Path(args.out)
    if out.suffix != ".npz":
        print(f"powersteer collect probe-pairs: --out {out}: give a file name ending in .npz", file=sys.stderr)
        return 2

    def progress(k: int, n: int) -> None:
        print(f"  {k}/{n} pairs", file=sys.stderr)

    if args.robot is not None:
        return _collect_on_robot(cfg, args, out, progress)
    pairs = collect_on_twin(cfg, args.samples, day=args.day, seed=args.seed, housing=args.housing,
                            progress=progress)
    save_pairs(pairs, out)
    print(f"wrote {len(pairs)} pairs (day {pairs.day}, {args.housing} housing) to {out}")
    return 0


def _collect_on_robot(cfg, args: argparse.Namespace, out: Path, progress) -> int:  # noqa: ANN001
    import signal

    import numpy as np

    from powersteer.correction.data import save_pairs
    from powersteer.correction.robot import collect_on_robot
    from powersteer.hardware import EXIT_USAGE, RunSession

    old: dict = {}

    def on_session(session) -> None:  # noqa: ANN001
        def stop(signum: int, frame: object) -> None:
            session.request_stop()

        old.update({s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)})

    try:
        pairs, session = collect_on_robot(cfg, args.robot, run_session=RunSession, wrist=args.wrist, probe=args.probe,
                                          samples=args.samples, day=args.day or 0, out_dir=args.log_dir,
                                          progress=progress, on_session=on_session)
    except ValueError as exc:
        print(f"powersteer collect probe-pairs: {exc}", file=sys.stderr)
        return EXIT_USAGE
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if pairs is None:
        print(f"powersteer collect probe-pairs: no pairs recorded ({session.exit_reason or 'the session ended'})",
              file=sys.stderr)
        return session.exit_code or 1
    save_pairs(pairs, out)
    ok = np.all(np.isfinite(pairs.reference_sensor), axis=1)
    print(f"wrote {len(pairs)} pairs ({int(ok.sum())} with a wrist reference; day {pairs.day}, robot {args.robot}) "
          f"to {out}; session log in {session.out}")
    return 0


def run_fit(args: argparse.Namespace) -> int:
    import numpy as np

    from powersteer.correction.data import load_pairs
    from powersteer.correction.evaluate import axis_correlation, axis_rmse, plot_regression
    from powersteer.correction.io import save_correction
    from powersteer.correction.linear import fit_linear
    from powersteer.correction.network import random_split, train_networks

    cfg = load_config(args.config, args.overrides)
    try:
        pairs = load_pairs(args.pairs)
    except ValueError as exc:
        print(f"powersteer probe-correction fit: {exc}", file=sys.stderr)
        return 2
    method = args.method or cfg.probe_correction.method
    target = args.target or ("truth" if np.all(np.isfinite(pairs.truth_sensor)) else "reference")
    Y, F = pairs.reading_sensor, pairs.target(target)
    sp = random_split(len(pairs), cfg.probe_correction.network)
    noise = cfg.probe_correction.sensor_noise_std_n
    if method == "network":
        corr = train_networks(Y, F, cfg.probe_correction.network, split=sp, sensor_noise_std_n=noise).correction
        saved = corr
    else:
        saved = fit_linear(Y, F, cfg.probe_correction.linear, rows=sp["train"], sensor_noise_std_n=noise)
        corr = saved.correction
    pred = corr.batch(Y)
    te = sp["test"]
    rm, rc = axis_rmse(pred[te], F[te]), axis_correlation(pred[te], F[te])
    meta = {"method": method, "target": target, "pairs": str(args.pairs), "day": pairs.day,
            "test_rmse_n": rm, "test_correlation": rc, "output_noise_std_n": corr.output_noise_std_n.tolist()}
    save_correction(saved, args.out, meta)
    if args.plots:
        Path(args.plots).mkdir(parents=True, exist_ok=True)
        plot_regression(pred[te], F[te], Path(args.plots) / f"regression_{method}.png", f"{method}, test rows")
    print(f"{method}: test RMSE x/y/z {' / '.join(f'{v:.3f}' for v in rm)} N, correlation "
          f"{' / '.join(f'{v:.3f}' for v in rc)}, output noise x/y/z "
          f"{' / '.join(f'{v:.3f}' for v in corr.output_noise_std_n)} N; saved to {args.out}")
    return 0


def run_drift(args: argparse.Namespace) -> int:
    from powersteer.correction.data import load_pairs
    from powersteer.correction.evaluate import drift_test, write_drift_plots
    from powersteer.correction.io import save_correction

    cfg = load_config(args.config, args.overrides)
    try:
        d0, d1 = load_pairs(args.day0), load_pairs(args.day1)
    except ValueError as exc:
        print(f"powersteer probe-correction drift: {exc}", file=sys.stderr)
        return 2
    rep = drift_test(cfg, d0, d1, target=args.target)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plots = write_drift_plots(rep, out)
    save_correction(rep.network.correction, out / "network_day0.npz", {"method": "network", "day": d0.day})
    save_correction(rep.linear, out / "linear_day0.npz", {"method": "linear_hysteresis", "day": d0.day})
    save_correction(rep.traces["online"], out / "linear_online_day1.npz",
                    {"method": "linear_hysteresis", "day": d1.day, "online_refit": True})
    (out / "report.json").write_text(json.dumps(rep.numbers, indent=2) + "\n")
    print(rep.table())
    print(f"\noutput: {out}/ (report.json, network_day0.npz, linear_day0.npz, linear_online_day1.npz, "
          + ", ".join(p.name for p in plots) + ")")
    return 0
