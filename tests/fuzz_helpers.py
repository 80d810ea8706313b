"""What the protocol decoder tests share: hypothesis settings and feeding a stream cut at arbitrary points."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings


def fuzz_settings(*suppress: HealthCheck) -> settings:
    """``POWERSTEER_FUZZ_EXAMPLES`` examples per test (200 by default; the long fuzz mode sets more), no
    deadline; the too-slow and data-too-large health checks are off, and ``suppress`` as well."""
    return settings(
        max_examples=int(os.environ.get("POWERSTEER_FUZZ_EXAMPLES", "200")),
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, *suppress],
    )


def chunked(data: bytes, cuts: list[int]) -> list[bytes]:
    """``data`` cut at the positions ``cuts`` (taken modulo ``len(data) + 1``), in order, nothing lost."""
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    return [data[a:b] for a, b in zip(points, points[1:], strict=False)]


def feed_all(dec, data: bytes, cuts: list[int]) -> list:
    """The frames ``dec`` delivers when ``data`` arrives in the pieces :func:`chunked` makes."""
    return [f for c in chunked(data, cuts) for f in dec.feed(c)]
