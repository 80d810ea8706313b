"""``powersteer demo``: the tour scenario on the digital twin (what ``make demo`` runs)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from powersteer.commands._args import add_config_args
    from powersteer.commands.sim import add_sim_args, run

    p = sub.add_parser("demo", help="run the ~30 s tour (static, circles, stroke, release, scan) on the twin")
    add_sim_args(p, default_scenario="tour")
    add_config_args(p)
    p.set_defaults(func=run)
