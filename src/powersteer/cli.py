"""The ``powersteer`` command. Each subcommand lives in ``powersteer.commands.<name>``."""

# The arrow points one way: this module imports the command modules; they never import it (their shared
# arguments are in powersteer.commands._args). A command named in COMMANDS whose module is missing is an
# error, not a silently absent subcommand.

from __future__ import annotations

import argparse
import importlib
import sys

from powersteer.config import ConfigError

#: Subcommand modules; each defines ``register(subparsers)`` which adds its parser and sets ``func``.
COMMANDS = ("config_cmd", "demo", "sim", "run", "emulate", "calibrate", "collect", "bench", "tune", "figures", "faults",
            "check")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="powersteer", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        module = f"powersteer.commands.{name}"
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name == module:
                raise ImportError(
                    f"powersteer: the command module {module} named in powersteer.cli.COMMANDS is missing; "
                    f"reinstall the package (make setup) or remove {name!r} from COMMANDS"
                ) from None
            raise
        register = getattr(mod, "register", None)
        if not callable(register):
            raise ImportError(f"powersteer: {module} has no register(subparsers) function; every command "
                              "module defines one (see powersteer.commands)")
        register(sub)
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
