"""Transparency metrics for hand-guided admittance control, as pure functions of numpy arrays.

Every function takes a time vector ``t`` (s, strictly increasing) and signals sampled on it
(1-D, or 2-D with one row per sample), and returns numbers in SI units unless its name says
otherwise (``_mm``, ``_ms``, ``_um``, ``_mrad``). Formulas and sources are in each docstring;
"lit. §x" refers to the project's literature notes (reference/literature.md §3).

One module per metric family: :mod:`.noise` (static noise), :mod:`.lag` (delay, filter response),
:mod:`.hand_force` (effort), :mod:`.release` (release and coast), :mod:`.smoothness` (SPARC, LDLJ,
tracking), :mod:`.contact` (contact force, jitter, lift-offs, drift), :mod:`.passivity`; :func:`summarize`
(:mod:`.summary`) turns a recorded run (:func:`powersteer.record.read_log`) into the one dictionary of
headline numbers that ``powersteer sim`` prints, and :func:`segment_summary` (:mod:`.segments`) does it per
labelled segment. Every name is importable from ``powersteer.analysis.metrics`` itself.
"""

from __future__ import annotations

from powersteer.analysis.metrics._signals import resample, speed_of
from powersteer.analysis.metrics.contact import contact_force_stats, hands_off_drift, lift_off_events, pose_jitter
from powersteer.analysis.metrics.hand_force import (
    ForceStats,
    apparent_damping,
    force_required_for_speed,
    hand_force_stats,
    hand_work,
)
from powersteer.analysis.metrics.lag import FrequencyResponse, frequency_response, xcorr_lag
from powersteer.analysis.metrics.noise import NoiseStats, noise_reduction, static_noise
from powersteer.analysis.metrics.passivity import apparent_admittance, first_nonpassive_frequency, min_port_energy
from powersteer.analysis.metrics.release import CoastResult, coasting, hysteresis_state, release_times
from powersteer.analysis.metrics.segments import DEFAULT_SEGMENT_KEYS, SEGMENT_KEYS, segment_summary
from powersteer.analysis.metrics.smoothness import ldlj, sparc, tracking_error
from powersteer.analysis.metrics.summary import LIMITER_REASONS, SUMMARY_KEYS, summarize

__all__ = [
    "NoiseStats",
    "FrequencyResponse",
    "CoastResult",
    "ForceStats",
    "static_noise",
    "noise_reduction",
    "segment_summary",
    "resample",
    "xcorr_lag",
    "frequency_response",
    "force_required_for_speed",
    "apparent_damping",
    "hand_force_stats",
    "hand_work",
    "hysteresis_state",
    "release_times",
    "coasting",
    "speed_of",
    "sparc",
    "ldlj",
    "tracking_error",
    "contact_force_stats",
    "pose_jitter",
    "lift_off_events",
    "hands_off_drift",
    "apparent_admittance",
    "first_nonpassive_frequency",
    "min_port_energy",
    "summarize",
    "LIMITER_REASONS",
    "SEGMENT_KEYS",
    "DEFAULT_SEGMENT_KEYS",
    "SUMMARY_KEYS",
]
