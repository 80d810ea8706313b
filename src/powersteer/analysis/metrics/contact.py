"""Contact and holds: contact-force stability, pose jitter, lift-offs and hands-off drift."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from powersteer.analysis.metrics._signals import _mask_window, _norm_rows, _signal, _time
from powersteer.analysis.metrics.release import _falling_times, hysteresis_state

__all__ = ["contact_force_stats", "hands_off_drift", "lift_off_events", "pose_jitter"]


def contact_force_stats(
    t: Any, f: Any, window: tuple[float, float] | None = None
) -> tuple[float, float, float]:
    """Contact-force stability during a hold (lit. §3.6): (mean, σ, peak-to-peak) of |F_contact| in
    ``window`` (the whole signal if None). ``f``: (N,) contact force or (N, 3) vectors (norm)."""
    t = _time(t)
    fm = _norm_rows(_signal(f, t.size, "f"))[_mask_window(t, window)]
    if fm.size < 2:
        raise ValueError("contact_force_stats: fewer than 2 samples in the window")
    return float(fm.mean()), float(fm.std(ddof=1)), float(np.ptp(fm))


def pose_jitter(t: Any, pose: Any, window: tuple[float, float] | None = None) -> dict[str, float]:
    """Probe pose jitter during a hold (lit. §3.6, image stability proxy): RMS and max distance of the
    position from its mean (µm) and RMS and max angle of the orientation from its mean (mrad).
    ``pose``: (N, 6) UR poses (x, y, z, rotation vector)."""
    t = _time(t)
    p = _signal(pose, t.size, "pose")
    if p.ndim != 2 or p.shape[1] != 6:
        raise ValueError(f"pose must be (N, 6) x, y, z, rx, ry, rz (got {p.shape})")
    p = p[_mask_window(t, window)]
    if p.shape[0] < 2:
        raise ValueError("pose_jitter: fewer than 2 samples in the window")
    d = np.linalg.norm(p[:, :3] - p[:, :3].mean(axis=0), axis=1)
    rot = Rotation.from_rotvec(p[:, 3:])
    ang = (rot.mean().inv() * rot).magnitude()
    return {
        "position_rms_um": float(np.sqrt(np.mean(d * d)) * 1e6),
        "position_max_um": float(d.max() * 1e6),
        "angle_rms_mrad": float(np.sqrt(np.mean(ang * ang)) * 1e3),
        "angle_max_mrad": float(ang.max() * 1e3),
    }


def lift_off_events(
    t: Any, f: Any, contact_n: float, lift_off_n: float, window: tuple[float, float] | None = None
) -> np.ndarray:
    """Times of lift-offs ("bounces", SPEC §1/§3.5): the contact force falls from ≥ ``contact_n`` to below
    ``lift_off_n`` (< contact_n: hysteresis, so chatter around one threshold counts once). Only
    transitions inside ``window`` count. ``f``: (N,) contact force or (N, 3) vectors (norm)."""
    t = _time(t)
    fm = _norm_rows(_signal(f, t.size, "f"))
    state = hysteresis_state(fm, contact_n, lift_off_n, initial=False)
    times = _falling_times(t, fm, state, lift_off_n)
    if window is not None:
        times = times[(times >= window[0]) & (times <= window[1])]
    return times


def hands_off_drift(t: Any, position: Any, window: tuple[float, float] | None = None) -> float:
    """Hands-off drift (m): max_t |p(t) − p(t0)| of the TCP position over a window in which nobody
    touches the tool (a perfect holder stays put). ``position``: (N, 3) or (N, 6) poses."""
    t = _time(t)
    p = _signal(position, t.size, "position")
    if p.ndim != 2 or p.shape[1] < 3:
        raise ValueError(f"position must be (N, 3) or (N, 6) (got {p.shape})")
    p = p[_mask_window(t, window), :3]
    if p.shape[0] < 1:
        raise ValueError("hands_off_drift: no samples in the window")
    return float(np.max(np.linalg.norm(p - p[0], axis=1)))

