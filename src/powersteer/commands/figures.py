"""``powersteer figures``: the seed's Figs. 18-21 reproduced from twin runs."""

from __future__ import annotations

import argparse

from powersteer.config import load_config


def register(sub: argparse._SubParsersAction) -> None:
    from powersteer.commands._args import add_config_args

    p = sub.add_parser("figures", help="reproduce the seed's Figs. 18-21 on the twin")
    p.add_argument("--out", default="docs/figures", metavar="DIR", help="output folder (default docs/figures)")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    add_config_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from powersteer.analysis.figures import figures_markdown, make_figures

    cfg = load_config(args.config, args.overrides)
    n = make_figures(args.out, cfg, seed=args.seed)
    print(figures_markdown(n))
    print("written: " + ", ".join(n["paths"]))
    return 0
