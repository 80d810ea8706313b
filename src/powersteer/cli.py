"""The ``powersteer`` command. Each subcommand lives in ``powersteer.commands.<name>``."""

from __future__ import annotations

import argparse
import importlib
import sys

from powersteer.config import ConfigError

#: Subcommand modules; each defines ``register(subparsers)`` which adds its parser and sets ``func``.
COMMANDS = ("config_cmd", "demo", "sim", "run", "emulate", "calibrate", "collect", "bench", "tune", "figures", "faults",
            "check")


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="powersteer", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"powersteer.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"powersteer.commands.{name}":
                continue  # not built yet
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"powersteer: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("powersteer: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
