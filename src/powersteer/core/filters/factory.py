"""The ``filter`` parameter section and the factory: build a channel's filter from the registry (``filter.kind``).

Each filter module registers its kinds (:mod:`powersteer.core.registry`); the section's sub-sections are the
registered parameter classes (``[filter.butterworth]``, ...) after the per-channel noise sections the Kalman
kinds share (``[filter.wrist_force]``, ...).
"""

from __future__ import annotations

import math

from pydantic import create_model, field_validator

from powersteer.core import registry
from powersteer.core.filters.base import StreamFilter
from powersteer.core.filters.butter_kalman import white_noise_gain
from powersteer.core.filters.kalman import KalmanChannelParams
from powersteer.core.schema import F, Section

__all__ = ["make_filter", "CHANNELS", "KINDS", "white_noise_gain", "FilterParams"]

#: the three filtered channels and their config attribute
CHANNELS = ("wrist_force", "wrist_torque", "probe_force")
#: the filters registered when the schema was built (:func:`powersteer.core.registry.names` for the current list)
KINDS = registry.names("filter")


class _FilterKind(Section):
    kind: str = F(
        "scheduled",
        "the bench's winner on the twin (docs/README.md, docs/bench/bench.md: the only configuration meeting all "
        "five targets); the seed's 9-state Kalman filter (SPEC §3.4) is configs/seed.toml",
    )
    wrist_force: KalmanChannelParams = F(KalmanChannelParams(), "SPEC §3.4: hand-force filter")
    wrist_torque: KalmanChannelParams = F(
        KalmanChannelParams(measurement_std=(0.03, 0.03, 0.03), jerk_psd=(1.0e2, 1.0e2, 1.0e2)),
        "SPEC §3.4: hand-torque filter; sigma 0.03 N·m is the issue's gravity-test torque noise",
    )
    probe_force: KalmanChannelParams = F(
        KalmanChannelParams(measurement_std=(0.05, 0.05, 0.05)),
        "SPEC §3.4: probe-force filter; 0.05 N sigma for a 3-axis probe sensor (assumed)",
    )

    @field_validator("kind")
    @classmethod
    def _registered(cls, v: str) -> str:
        return registry.check_name("filter", v)


#: the ``filter`` section: ``kind``, the per-channel noise, one sub-section per registered filter that has one
FilterParams = create_model("FilterParams", __base__=_FilterKind, __module__=__name__,
                            **registry.section_fields("filter"))


def make_filter(cfg: Section, channel: str, sensor_rate_hz: float) -> StreamFilter:
    """The filter registered as ``cfg.kind`` for one channel ("wrist_force", "wrist_torque" or "probe_force").

    ``cfg``: the ``filter`` parameters. ``sensor_rate_hz`` is the channel's nominal sensor rate: it sets the
    nominal period (used when an update follows no prediction, and for the steady-state gain) and the
    Butterworth design rate.
    """
    if channel not in CHANNELS:
        raise ValueError(f"unknown filter channel {channel!r}; use one of {', '.join(CHANNELS)}")
    try:
        rate = float(sensor_rate_hz)
    except (TypeError, ValueError):
        rate = math.nan
    if not 0.0 < rate < math.inf:
        raise ValueError(f"sensor_rate_hz must be a positive finite number, got {sensor_rate_hz!r}")
    try:
        entry = registry.get("filter", cfg.kind)
    except ValueError:
        known = ", ".join(registry.names("filter"))
        raise ValueError(f"unknown filter kind {cfg.kind!r}; use one of {known}") from None
    return entry.build(cfg, channel, rate)
