"""The MuJoCo digital twin: UR5 + probe tool + phantom + hand + sensor models + emulated UR controller.

The names below load on first use, so that ``powersteer.twin.params`` (read by the root configuration)
does not import MuJoCo.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from powersteer.twin.operator import HandIntent, OperatorModel
    from powersteer.twin.scenarios import SCENARIOS, scenario_names
    from powersteer.twin.sensors import LoadCellSample
    from powersteer.twin.twin import RenderUnavailable, Twin

_WHERE = {
    "HandIntent": "operator", "OperatorModel": "operator", "SCENARIOS": "scenarios", "scenario_names": "scenarios",
    "LoadCellSample": "sensors", "RenderUnavailable": "twin", "Twin": "twin",
}

__all__ = [
    "SCENARIOS",
    "HandIntent",
    "LoadCellSample",
    "OperatorModel",
    "RenderUnavailable",
    "Twin",
    "scenario_names",
]


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        value = getattr(importlib.import_module(f"powersteer.twin.{_WHERE[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'powersteer.twin' has no attribute {name!r}")
