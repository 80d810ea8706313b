"""The registry of the core's pluggable blocks: admittance laws, force filters and virtual fixtures.

Each block registers its name, its parameter class (a :class:`~powersteer.core.schema.Section`, or None when
it reads its parent section's shared keys) and its constructor, once, where it is defined::

    register("law", "deadband", DeadbandParams, build_deadband, source="SPEC §3.6")

From the registry come the configuration's ``law.kind`` / ``filter.kind`` / ``fixture.kind`` choices (an
unregistered name is refused with the registered ones listed), the per-kind parameter sub-sections
(``[law.deadband]``: :func:`section_fields`), the factories (``make_law``, ``make_filter``, ``make_fixture``),
the bench's lists and the command line's choices (:func:`names`).

Constructors, by registry kind:

* ``"law"``: ``build(params, angular_enabled) -> AdmittanceLaw`` (``params``: the law's own section);
* ``"filter"``: ``build(filter_params, channel, sensor_rate_hz) -> StreamFilter`` (the whole ``filter``
  section: several kinds share its per-channel noise sections);
* ``"fixture"``: ``build(fixture_params, period_s) -> Fixture`` (the whole ``fixture`` section, whose keys
  the fixtures share).

A block registered after the configuration schema was built (a plug-in, a test's toy law) is a valid
``kind``; its parameters are its parameter class's defaults (the schema has no TOML section for it).
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from pydantic_core import PydanticCustomError

from powersteer.core.schema import F, Section

__all__ = ["Entry", "KINDS", "register", "unregister", "names", "get", "check_name", "section_fields", "params_of",
           "load_package"]

#: the registry kinds and what each registers
KINDS = {"law": "admittance law", "filter": "force filter", "fixture": "virtual fixture"}


@dataclass(frozen=True)
class Entry:
    """One registered block."""

    kind: str
    name: str
    params_cls: type[Section] | None
    build: Callable[..., Any]
    source: str = ""


_ENTRIES: dict[str, dict[str, Entry]] = {k: {} for k in KINDS}
#: the package of each kind's built-in blocks (imported on first use of the kind, so they are registered)
_BUILT_IN = {"law": "powersteer.core.laws", "filter": "powersteer.core.filters", "fixture": "powersteer.core.fixtures"}


def _table(kind: str) -> dict[str, Entry]:
    if kind not in _ENTRIES:
        raise ValueError(f"registry: kind {kind!r} must be one of {', '.join(KINDS)}")
    importlib.import_module(_BUILT_IN[kind])   # a no-op once imported (also while it is being imported)
    return _ENTRIES[kind]


def register(kind: str, name: str, params_cls: type[Section] | None, build: Callable[..., Any],
             source: str = "") -> Entry:
    """Register a block under ``kind`` ("law", "filter" or "fixture"); a name may be registered once."""
    table = _table(kind)
    if not (isinstance(name, str) and name.isidentifier()):
        raise ValueError(f"registry: a {KINDS[kind]} name must be an identifier (a TOML key), got {name!r}")
    if name in table:
        raise ValueError(f"registry: {kind} {name!r} is already registered; unregister it first or pick another name")
    if params_cls is not None and not (isinstance(params_cls, type) and issubclass(params_cls, Section)):
        raise ValueError(f"registry: the parameter class of {kind} {name!r} must be a Section subclass or None")
    entry = Entry(kind, name, params_cls, build, source)
    table[name] = entry
    return entry


def unregister(kind: str, name: str) -> None:
    """Remove a registered block (tests and plug-ins clean up with this)."""
    _table(kind).pop(name, None)


def names(kind: str) -> tuple[str, ...]:
    """The registered names of ``kind``, in registration order."""
    return tuple(_table(kind))


def get(kind: str, name: str) -> Entry:
    """The entry of a registered name, or a ValueError listing the registered ones."""
    table = _table(kind)
    entry = table.get(name)
    if entry is None:
        raise ValueError(f"{kind}.kind = {name!r} is not a registered {KINDS[kind]}; choose one of "
                         f"{', '.join(table)}")
    return entry


def check_name(kind: str, name: str) -> str:
    """``name`` if registered (the configuration's ``kind`` validator), else a ValueError listing the registered
    names (worded for the configuration's message, which already names the key and the value)."""
    table = _table(kind)
    if name not in table:
        raise PydanticCustomError("registered_kind", "not a registered {what}; choose one of {known}",
                                  {"what": KINDS[kind], "known": ", ".join(table)})
    return name


def section_fields(kind: str) -> dict[str, Any]:
    """``{name: (params_cls, F(default, source))}`` for every registered block of ``kind`` with its own
    parameter class: the sub-sections of the parent section (``pydantic.create_model`` fields)."""
    return {e.name: (e.params_cls, F(e.params_cls(), e.source))
            for e in _table(kind).values() if e.params_cls is not None}


def params_of(parent: Section, entry: Entry) -> Section | None:
    """The block's own parameters in ``parent`` (its sub-section; the defaults if the schema has none)."""
    if entry.params_cls is None:
        return None
    own = getattr(parent, entry.name, None)
    return own if isinstance(own, entry.params_cls) else entry.params_cls()


def load_package(package: str, path: Iterable[str]) -> list[str]:
    """Import every module of ``package`` (its ``__path__``) not imported yet, in name order, so that a block's
    module registers itself by being there: adding a law or a filter is one file in ``core/laws/`` or
    ``core/filters/``. Modules whose name starts with ``_`` are left alone. Returns the modules imported."""
    loaded = []
    for m in sorted(pkgutil.iter_modules(list(path)), key=lambda m: m.name):
        name = f"{package}.{m.name}"
        if m.name.startswith("_") or name in sys.modules:
            continue
        importlib.import_module(name)
        loaded.append(name)
    return loaded
