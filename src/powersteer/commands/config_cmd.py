"""``powersteer config show|check``."""

from __future__ import annotations

import argparse

from powersteer.config import dump_toml, load_config


def register(sub: argparse._SubParsersAction) -> None:
    from powersteer.commands._args import add_config_args

    p = sub.add_parser("config", help="print or validate the configuration")
    csub = p.add_subparsers(dest="action", required=True)
    show = csub.add_parser("show", help="print the effective configuration as commented TOML")
    add_config_args(show)
    show.set_defaults(func=_show)
    check = csub.add_parser("check", help="validate a configuration file")
    check.add_argument("file", help="TOML configuration file")
    check.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    check.set_defaults(func=_check)


def _show(args: argparse.Namespace) -> int:
    print(dump_toml(load_config(args.config, args.overrides)), end="")
    return 0


def _check(args: argparse.Namespace) -> int:
    load_config(args.file, args.overrides)
    print(f"{args.file}: valid")
    return 0
