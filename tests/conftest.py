"""Test-suite layout: tests that run against wall-clock emulators are marked ``realtime``.

Those tests drive the emulated bench (a UR controller, Robotiq and probe sensors served in real time by
another process) and judge timing (stale samples, watchdogs, re-connects, rates). On a 2-core machine they
must not share the cores with a second pytest worker, so ``make test`` runs the rest in parallel first and
then these one at a time (``-m realtime``); see the Makefile.

A real-time test file says so itself, at module level, below its imports::

    pytestmark = pytest.mark.realtime

As a guard, collection stops with a usage error naming the file when a test module imports an emulator
(anything from ``powersteer.emulators`` at module level, except the pseudo-terminal pair
``powersteer.emulators.pty`` that offline reader tests use) without carrying that marker. Emulators imported
inside a test function are not seen by the guard: mark such files by hand.
"""

from __future__ import annotations

import types

import pytest

_EMULATORS = "powersteer.emulators"
_OFFLINE_OK = frozenset({"powersteer.emulators.pty"})


def _emulator_imports(module: types.ModuleType) -> list[str]:
    """The powersteer.emulators modules a test module holds names from at module level."""
    found = set()
    for value in vars(module).values():
        name = value.__name__ if isinstance(value, types.ModuleType) else getattr(value, "__module__", None)
        if isinstance(name, str) and (name == _EMULATORS or name.startswith(_EMULATORS + ".")):
            if name not in _OFFLINE_OK:
                found.add(name)
    return sorted(found)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    unmarked: dict[str, list[str]] = {}
    for item in items:
        module = getattr(item, "module", None)
        if module is None or item.get_closest_marker("realtime") is not None:
            continue
        uses = _emulator_imports(module)
        if uses:
            unmarked.setdefault(item.nodeid.split("::")[0], uses)
    if unmarked:
        lines = [f"  {path}: imports {', '.join(uses)}" for path, uses in sorted(unmarked.items())]
        raise pytest.UsageError(
            "test files import the real-time emulators but are not marked realtime:\n" + "\n".join(lines)
            + "\nadd `pytestmark = pytest.mark.realtime` below the file's imports (see tests/conftest.py)"
        )
