"""Small helpers for the hot path's plain-float vectors (shared by the controller, laws, fixtures and safety).

The wrench and twist functions are the plain-float forms of :func:`powersteer.core.frames.rotate_wrench`,
:func:`powersteer.core.frames.transport_wrench` and :func:`powersteer.core.fixtures.contact_compensate`
(tested against them): numpy costs microseconds per call on 3-vectors, these cost a few hundred
nanoseconds. Rows are a rotation matrix as three 3-tuples (``frames.rotvec_to_rows`` or ``R.tolist()``);
wrenches are ``[Fx, Fy, Fz, Tx, Ty, Tz]``, twists ``[vx, vy, vz, wx, wy, wz]``, as lists of floats.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "Vec", "floats", "all_finite", "mat_vec", "rotate_wrench", "transport_wrench", "remove_force_at", "twist_at",
]

Vec = Sequence[float] | np.ndarray


def floats(x: Vec, n: int, name: str) -> list[float]:
    """``n`` plain floats from a numpy array or a sequence, or a ValueError naming ``name``."""
    try:
        v = x.tolist() if isinstance(x, np.ndarray) else [float(e) for e in x]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected {n} numbers, got {x!r}") from None
    if len(v) != n:
        raise ValueError(f"{name}: expected {n} numbers, got {len(v)} ({x!r})")
    return v


def all_finite(v: list[float]) -> bool:
    """True if every element is finite (a finite sum implies it; an overflowing sum falls back to a scan)."""
    return math.isfinite(sum(v)) or all(math.isfinite(e) for e in v)


def mat_vec(rows: Sequence[Sequence[float]], x: float, y: float, z: float) -> tuple[float, float, float]:
    """``R @ (x, y, z)`` on plain floats; ``rows``: the three rows of ``R``."""
    r0, r1, r2 = rows
    return (
        r0[0] * x + r0[1] * y + r0[2] * z,
        r1[0] * x + r1[1] * y + r1[2] * z,
        r2[0] * x + r2[1] * y + r2[2] * z,
    )


def rotate_wrench(b_rows_a: Sequence[Sequence[float]], wrench_a: Sequence[float]) -> list[float]:
    """A wrench re-expressed in a rotated frame, same reference point: ``[R f, R τ]``
    (:func:`powersteer.core.frames.rotate_wrench` on plain floats)."""
    fx, fy, fz = mat_vec(b_rows_a, wrench_a[0], wrench_a[1], wrench_a[2])
    tx, ty, tz = mat_vec(b_rows_a, wrench_a[3], wrench_a[4], wrench_a[5])
    return [fx, fy, fz, tx, ty, tz]


def transport_wrench(p: Sequence[float], wrench: Sequence[float]) -> list[float]:
    """The same wrench about a new reference point, same axes: ``τ' = τ + p × f``; ``p``: the old reference
    point seen from the new one (:func:`powersteer.core.frames.transport_wrench` with ``R = I``)."""
    px, py, pz = p
    fx, fy, fz, tx, ty, tz = wrench
    return [fx, fy, fz, tx + (py * fz - pz * fy), ty + (pz * fx - px * fz), tz + (px * fy - py * fx)]


def remove_force_at(wrench: Sequence[float], force: Sequence[float], r: Sequence[float]) -> list[float]:
    """``wrench`` minus a force acting at ``r`` (from the wrench's reference point) and its moment ``r × f``:
    SPEC §3.5 eq. 12 (:func:`powersteer.core.fixtures.contact_compensate` with a lever, on plain floats)."""
    px, py, pz = force
    rx, ry, rz = r
    fx, fy, fz, tx, ty, tz = wrench
    return [fx - px, fy - py, fz - pz, tx - (ry * pz - rz * py), ty - (rz * px - rx * pz), tz - (rx * py - ry * px)]


def twist_at(twist: Sequence[float], p: Sequence[float]) -> list[float]:
    """The twist of the same rigid motion at a new point, same axes: ``v' = v - ω × p``; ``p``: the old
    reference point seen from the new one (the velocity of the new point is ``v + ω × (-p)``)."""
    px, py, pz = p
    vx, vy, vz, wx, wy, wz = twist
    return [vx - wy * pz + wz * py, vy - wz * px + wx * pz, vz - wx * py + wy * px, wx, wy, wz]
