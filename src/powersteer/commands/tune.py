"""``powersteer tune``: Kalman noise parameters from a log (maximum likelihood), or a search on the twin."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from powersteer.config import ConfigError, load_config
from powersteer.core import registry

#: the channels of ``tune kalman --channel`` (analysis.tuning.CHANNELS) as the help describes them
CHANNEL_HELP = {
    "wrist_force": "hand force, N: columns 0-2 of the wrist wrench",
    "wrist_torque": "hand torque, N·m: columns 3-5 of the wrist wrench",
    "probe_force": "the probe sensor's force, N, from /probe/raw",
}


def register(sub: argparse._SubParsersAction) -> None:
    from powersteer.commands._args import add_config_args

    p = sub.add_parser("tune", help="tune the Kalman filter from a log, or search parameters on the twin")
    tsub = p.add_subparsers(dest="tune_command", required=True)
    k = tsub.add_parser(
        "kalman", help="fit measurement sigma and jerk PSD q per axis from a recorded log",
        description="Fit a Kalman filter channel's measurement sigma and jerk PSD q per axis by maximum likelihood "
        "on the innovations of a recorded log, and print them as config TOML.",
        epilog="Log time is the clock the log was recorded on: simulation time from 0 s for powersteer sim logs, "
        "the PC's monotonic clock (time.monotonic(), seconds since boot, e.g. 21515.3) for powersteer run logs. "
        "The command prints the span of the topic it reads. Record a hands-off stretch with the robot still.")
    k.add_argument("log", metavar="LOG", help="MCAP log written by powersteer sim or powersteer run")
    k.add_argument("--channel", default="wrist_force", choices=list(CHANNEL_HELP),
                   help="filter channel to fit and write (default wrist_force): "
                   + "; ".join(f"{c}: {h}" for c, h in CHANNEL_HELP.items()))
    k.add_argument("--topic", default=None,
                   help="read the channel's input from this topic instead (wrist channels: /wrist/compensated "
                   "or /wrist/raw; probe_force: /probe/raw)")
    w = k.add_mutually_exclusive_group()
    w.add_argument("--window", nargs=2, type=float, default=None, metavar=("T0", "T1"),
                   help="use only the samples with T0 <= t <= T1 in log time (s; see below: a run log's times are "
                   "the PC's monotonic clock, not seconds from the start)")
    w.add_argument("--window-rel", nargs=2, type=float, default=None, metavar=("T0", "T1"),
                   help="as --window, in seconds from the log's first message (on sim logs, the same as --window)")
    k.add_argument("--out", default=None, metavar="FILE.toml", help="write the tuned values as config TOML")
    add_config_args(k)
    k.set_defaults(func=run_kalman)
    s = tsub.add_parser("search", help="random search of a filter's parameters against the bench score")
    s.add_argument("--filter", dest="kind", default="kalman",
                   choices=["kalman", "kalman_steady", "seed_kalman", "one_euro", "scheduled"])
    s.add_argument("--law", action="append", default=None, choices=list(registry.names("law")),
                   help="law(s) to pair with (default deadband; repeatable)")
    s.add_argument("--sigmoid", action="store_true", help="also search the sigmoid law's centre and width")
    s.add_argument("--budget", type=int, default=None, help="candidates (default evaluation.search_budget)")
    s.add_argument("--out", default=None, metavar="FILE.toml", help="write the best candidate as config TOML")
    add_config_args(s)
    s.set_defaults(func=run_search)


def run_kalman(args: argparse.Namespace) -> int:
    from powersteer.analysis.tuning import CHANNELS, channel_from_log, tune_kalman, tuned_toml

    cfg = load_config(args.config, args.overrides)
    out = Path(args.out) if args.out else None
    try:
        if out is not None and not out.parent.is_dir():
            raise ValueError(f"--out {out}: the folder {out.parent} does not exist; create it first")
        data = channel_from_log(args.log, args.channel, args.topic, cfg,
                                window=tuple(args.window) if args.window else None,
                                window_rel=tuple(args.window_rel) if args.window_rel else None)
        fits = tune_kalman(data.t, data.values, seq=data.seq, axes=data.axes, evaluation=cfg.evaluation)
        text = tuned_toml(fits, args.channel, source=str(Path(args.log).name),
                          base=getattr(cfg.filter, args.channel))
        if out is not None:
            out.write_text(text)
    except (ValueError, OSError) as exc:
        msg = str(exc)
        print(f"powersteer {msg}" if msg.startswith("tune kalman:") else f"powersteer tune kalman: {msg}",
              file=sys.stderr)
        return 2
    spec = CHANNELS[args.channel]
    dt = fits[0].dt
    print(f"{args.log}: {data.t.size} samples of {data.topic} at {1.0 / dt:.1f} Hz ({args.channel}: "
          f"{spec.what}, {spec.unit}), t = {data.t[0]:.2f}-{data.t[-1]:.2f} s of log time "
          f"({data.t[0] - data.log_start:.2f}-{data.t[-1] - data.log_start:.2f} s from its start)")
    for note in data.notes:
        print(f"  note: {note}")
    burn_in = cfg.evaluation.tune_burn_in_samples
    if fits[0].segments > 1:
        print(f"  note: {fits[0].segments} contiguous stretches (missing samples between them), each filtered "
              f"from its own start; {fits[0].n} innovations fitted (the first {burn_in} of each are dropped)")
    else:
        print(f"  {fits[0].n} innovations fitted (the first {burn_in}, the filter's start-up, are dropped)")
    print(f"{'axis':<5}{'sigma':>10}{'q':>12}{'NIS':>8}  {'95 % band':<15}{'whiteness':>10}  consistent")
    for fi in fits:
        print(f"{fi.axis:<5}{fi.sigma:>10.4g}{fi.q:>12.4g}{fi.nis_mean:>8.3f}  "
              f"{fi.nis_band[0]:.3f}..{fi.nis_band[1]:.3f}  {100 * fi.whiteness_outside:>8.0f} %  "
              f"{'yes' if fi.consistent else 'no'}{'' if fi.converged else ' (at a search bound)'}")
    if out is not None:
        print(f"written: {out}")
    else:
        print("\n" + text)
    return 0


def run_search(args: argparse.Namespace) -> int:
    from powersteer.analysis.bench import print_progress
    from powersteer.analysis.tuning import overrides_toml, search

    cfg = load_config(args.config, args.overrides)
    if args.budget is not None and args.budget < 1:
        raise ConfigError("--budget must be at least 1")
    res = search(cfg, args.kind, budget=args.budget, laws=tuple(args.law or ("deadband",)), sigmoid=args.sigmoid,
                 progress=print_progress)
    for e in res[:10]:
        s = e["summary"]
        print(f"{e['label']:<22} {s['targets_met']}/5 score {s['score']:6.2f}  reduction "
              f"{s['noise_reduction'] or float('nan'):.2f}  lag {s['phase_lag_ms'] or float('nan'):6.1f} ms  coast "
              f"{s['coast_mm'] or float('nan'):.2f} mm  lift-offs {s['lift_offs']}  stable "
              f"{s['stable_stiffness_n_per_m']}  {' '.join(e['overrides'])}")
    best = res[0]
    text = overrides_toml(best["overrides"], f"powersteer tune search: best of {len(res)} ({best['label']}, "
                          f"{best['summary']['targets_met']}/5 targets, score {best['summary']['score']:.2f})")
    if args.out:
        Path(args.out).write_text(text + "\n")
        print(f"written: {args.out}")
    else:
        print("\n" + text)
    return 0
