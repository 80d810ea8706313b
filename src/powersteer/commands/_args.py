"""Arguments shared by every subcommand (the ``powersteer`` command itself is :mod:`powersteer.cli`)."""

from __future__ import annotations

import argparse


def add_config_args(p: argparse.ArgumentParser) -> None:
    """``--config FILE`` and repeated ``--set dotted.key=value``: accepted by every command."""
    p.add_argument("--config", metavar="FILE", help="TOML configuration file")
    p.add_argument(
        "--set",
        dest="overrides",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="override one key, e.g. --set law.kind=sigmoid (repeatable)",
    )
