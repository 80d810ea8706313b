"""The command table: every listed command module is loaded, and a missing one is an error naming it."""

from __future__ import annotations

import argparse

import pytest

from powersteer import cli


def test_every_listed_command_is_a_subcommand():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    # config_cmd registers "config"; the others register under their module name (collect adds one more)
    assert {"config", "demo", "sim", "run", "emulate", "calibrate", "collect", "bench", "tune", "figures",
            "faults"} <= set(sub.choices)


def test_a_missing_command_module_is_an_error_naming_it(monkeypatch):
    monkeypatch.setattr(cli, "COMMANDS", (*cli.COMMANDS, "no_such_command"))
    with pytest.raises(ImportError, match=r"powersteer\.commands\.no_such_command .*is missing.*COMMANDS"):
        cli.build_parser()


def test_a_command_module_without_register_is_an_error(monkeypatch):
    monkeypatch.setattr(cli, "COMMANDS", ("_args",))  # a module of the package that registers nothing
    with pytest.raises(ImportError, match=r"powersteer\.commands\._args has no register"):
        cli.build_parser()
