"""The schema helpers every parameter section is built with: ``F(default, source, **bounds)``, the
:class:`Section` base and :class:`ConfigError`; vector types with their bounds.

Core and every room declare their sections with these; :mod:`powersteer.config` composes the root and
re-exports them. Nothing here imports the rest of the project.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["ConfigError", "F", "Section", "Vec3", "PosVec3", "NonNegVec3", "Vec6", "PosVec6", "NonNegVec6", "Vec3x6"]


class ConfigError(ValueError):
    """A configuration value is wrong; the message names the key, the value and the fix."""


def F(default: Any, source: str, **kw: Any) -> Any:
    """A field with a default and the documented source of that default."""
    return Field(default, json_schema_extra={"source": source}, **kw)


Vec3 = tuple[float, float, float]
PosVec3 = tuple[
    Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)]
]
NonNegVec3 = tuple[
    Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)]
]


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


Vec6 = tuple[float, float, float, float, float, float]
PosVec6 = tuple[
    Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)],
    Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)],
]
NonNegVec6 = tuple[
    Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)],
    Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)],
]
Vec3x6 = tuple[Vec3, Vec3, Vec3, Vec3, Vec3, Vec3]
