"""Stiff grips (issue 19): a tense hand on the 20 cm stroke (``stiff-grip``), the twin's truth judging.

:func:`run_grip_cases` runs one stroke per hand stiffness (:data:`GRIP_STIFFNESS_N_PER_M`);
:func:`grip_figures` reads a run's log: the oscillation's onset (the robot feeding power into the hand), its
detection by the grip stabilizer (``core/grip.py``), the speed after it, the oscillation's peak-to-peak 1 s after
the detection (band-passed to :data:`GRIP_BAND_HZ`, the hand's release at the stroke's end left out) and where the
stroke ended; :func:`grip_acceptance` checks issue 19's bounds. The reliability page's section:
:func:`powersteer.analysis.fault_report.grip_lines`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from powersteer.config import Config
from powersteer.record import TOPIC_COMMAND, TOPIC_ROBOT_STATE, TOPIC_TRUTH

__all__ = ["GRIP_STIFFNESS_N_PER_M", "GRIP_BAND_HZ", "GRIP_ONSET_W", "GRIP_RELEASE_FRACTION", "GRIP_PLATEAU_FRACTION",
           "GRIP_RELEASE_SETTLE_S", "grip_figures", "grip_acceptance", "run_grip_cases"]

#: the tense hands of the fault matrix (issue 19): stiff-grip strokes the loop, unaided, turns into a limit cycle
GRIP_STIFFNESS_N_PER_M = (9000.0, 20000.0)
#: the oscillation's band: the limit cycle runs at 2.3-6 Hz, the 20 cm stroke's own force lies below 1 Hz
GRIP_BAND_HZ = (2.0, 10.0)
#: W: the robot feeding this much power into the hand marks the oscillation's onset (normal guiding never does)
GRIP_ONSET_W = 0.5
#: the hand's release at the stroke's end: the true hand force along the stroke falls below this fraction of its
#: largest value since 1 s after the detection (the stiff hand's pull ends as the tool reaches the hand: 80 N to
#: 0 within ~40 ms at 20000 N/m, a step, not an oscillation)
GRIP_RELEASE_FRACTION = 0.5
#: the release begins at the last instant before that with the force within this fraction of its running maximum
#: (the plateau's end: the stretch before the release is measured up to there, without the fall's start)
GRIP_PLATEAU_FRACTION = 0.95
#: s after the release left out of the oscillation's measure: the tool's stop against the let-go hand (one
#: over- and undershoot within ~0.2 s, measured at 20000 N/m); the zero-phase band-pass of an 80 N step still
#: reads 0.8 N peak-to-peak 0.5 s away from it (1 %)
GRIP_RELEASE_SETTLE_S = 0.5


def _band_ptp(x: Any, dt: float, i0: int, i1: int) -> float | None:
    """Peak-to-peak of ``x[i0:i1]`` band-passed to ``GRIP_BAND_HZ`` at zero phase, the filter run on that stretch
    alone (a step outside it does not leak in); None when the stretch is shorter than a period of the band's low
    edge."""
    from scipy.signal import butter, sosfiltfilt

    if i1 - i0 < int(1.0 / (GRIP_BAND_HZ[0] * dt)):
        return None
    sos = butter(2, GRIP_BAND_HZ, btype="bandpass", fs=1.0 / dt, output="sos")
    return float(np.ptp(sosfiltfilt(sos, x[i0:i1])))


def grip_figures(log: Any, stroke_m: float, cap_mps: float) -> dict[str, Any]:
    """A stiff-grip run's figures, the twin's truth judging (times in s from arming): ``onset_s`` (the first
    instant the true hand force times the measured TCP velocity is below -``GRIP_ONSET_W``), ``detect_s`` (the
    first command with the reason ``oscillation``), ``detect_delay_ms``, the largest commanded speed and the
    speed-capped cycles after the detection, ``release_s`` (the hand's release at the stroke's end,
    ``GRIP_RELEASE_FRACTION``), ``ptp_after_1s_n`` (the oscillation's peak-to-peak from 1 s after the detection to
    the end: the true hand force along the stroke band-passed to ``GRIP_BAND_HZ`` at zero phase, the larger of the
    stretch before the release (up to its plateau's end, ``GRIP_PLATEAU_FRACTION``) and the one from
    ``GRIP_RELEASE_SETTLE_S`` after it; each filtered on its own, so the
    release's step is not counted as an oscillation; None if neither stretch is a band period long),
    ``release_undershoot_n`` (the most negative true force along the stroke in the settle after the release: the
    tool pushing back into the let-go hand), ``stroke_error_mm`` (how far the TCP ended from the start plus the
    stroke) and ``bench_ptp_n`` (the bench's stability criterion: peak-to-peak of |true hand force| over the last
    second)."""
    cmd, rs, tr = log[TOPIC_COMMAND], log[TOPIC_ROBOT_STATE], log[TOPIC_TRUTH]
    n = min(len(cmd), len(rs), len(tr))
    reasons = cmd["reasons"][:n]
    armed = np.flatnonzero(["not_armed" not in r for r in reasons])
    t = cmd.t[:n] - float(cmd.t[armed[0]])
    f_true, v = tr["hand_wrench_base"][:n, :3], rs["tcp_twist"][:n, :3]
    speed = np.linalg.norm(cmd["twist"][:n, :3], axis=1)
    osc = np.array(["oscillation" in r for r in reasons])
    capped = np.array(["speed_cap" in r for r in reasons])
    onset_i = np.flatnonzero((np.sum(f_true * v, axis=1) < -GRIP_ONSET_W) & (t > 0))
    det_i = np.flatnonzero(osc)
    onset = float(t[onset_i[0]]) if onset_i.size else None
    det = float(t[det_i[0]]) if det_i.size else None
    dt = float(np.median(np.diff(t)))
    fx = f_true[:, 0]
    after = t > det if det is not None else np.zeros(n, bool)
    i1 = int(np.searchsorted(t, det + 1.0)) if det is not None else n
    # the release: |F| below GRIP_RELEASE_FRACTION of its running maximum since i1
    i_rel, i_plateau, release = n, n, None
    if i1 < n:
        a = np.abs(fx[i1:])
        peak = np.maximum.accumulate(a)
        rel = np.flatnonzero(a < GRIP_RELEASE_FRACTION * peak)
        if rel.size:
            i_rel = i1 + int(rel[0])
            release = float(t[i_rel])
            high = np.flatnonzero(a[: rel[0]] >= GRIP_PLATEAU_FRACTION * peak[: rel[0]])
            i_plateau = i1 + (int(high[-1]) if high.size else 0)
    i_settled = min(n, i_rel + int(round(GRIP_RELEASE_SETTLE_S / dt)))
    parts = [x for x in (_band_ptp(fx, dt, i1, i_plateau), _band_ptp(fx, dt, i_settled, n)) if x is not None]
    x = tr["tcp_pose"][:n, 0]
    fm = np.linalg.norm(f_true, axis=1)
    last = t >= t[-1] - 1.0
    return {
        "onset_s": onset, "detect_s": det,
        "detect_delay_ms": None if onset is None or det is None else 1000.0 * (det - onset),
        "max_speed_after_mps": float(speed[after].max()) if after.any() else None,
        "capped_after": int(np.count_nonzero(capped & after)),
        "reached_cap_after": bool(after.any() and float(speed[after].max()) >= cap_mps - 1e-9),
        "release_s": release,
        "ptp_after_1s_n": max(parts) if parts else None,
        "release_undershoot_n": float(fx[i_rel:i_settled].min()) if i_rel < i_settled else None,
        "stroke_error_mm": 1000.0 * abs((x[-1] - x[int(np.searchsorted(t, 0.0))]) - stroke_m),
        "bench_ptp_n": float(np.ptp(fm[last])),
        "hand_force_peak_n": float(fm.max()),
    }


def grip_acceptance(row: dict[str, Any]) -> list[str]:
    """Issue 19's bounds on a stiff grip: detected within 300 ms of the onset, the speed never at the cap after,
    the oscillation below 2 N peak-to-peak from 1 s after, the stroke completed within 1 cm."""
    bad = []
    if row["detect_s"] is None:
        if row["onset_s"] is not None or row["bench_ptp_n"] >= 2.0:
            bad.append("an oscillation was not detected")
    else:
        if row["detect_delay_ms"] is None or row["detect_delay_ms"] > 300.0:
            bad.append(f"detected {row['detect_delay_ms']:.0f} ms after the onset (> 300 ms)")
        if row["reached_cap_after"]:
            bad.append("the speed reached the cap after the detection")
        if row["ptp_after_1s_n"] is None:
            bad.append("the oscillation's decay could not be measured (no stretch of a band period from 1 s after "
                       "the detection, release excluded)")
        elif row["ptp_after_1s_n"] >= 2.0:
            bad.append(f"{row['ptp_after_1s_n']:.2f} N peak-to-peak 1 s after the detection (>= 2 N)")
    if row["stroke_error_mm"] > 10.0:
        bad.append(f"the stroke ended {row['stroke_error_mm']:.1f} mm from the hand's target (> 10 mm)")
    return bad


def run_grip_cases(cfg: Config, out_dir: str | Path, stiffness: Iterable[float] = GRIP_STIFFNESS_N_PER_M,
                   progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """One ``stiff-grip`` run per hand stiffness (seed ``faults.matrix_seed``), each row with its figures and its
    ``violations``."""
    from powersteer.record import read_log
    from powersteer.sim import run_sim

    rows = []
    for k in stiffness:
        if progress is not None:
            progress(f"twin: stiff-grip {k:g} N/m")
        sp = cfg.twin.scenario.model_copy(update={"stiff_grip_stiffness_n_per_m": float(k)})
        c = cfg.model_copy(update={"twin": cfg.twin.model_copy(update={"scenario": sp})})
        d = Path(out_dir) / "grip" / f"stiff-grip-{k:g}"
        run_sim(c, "stiff-grip", seed=cfg.faults.matrix_seed, out_dir=d, plots=False, snapshot=False)
        row = {"case": f"stiff-grip {k:g} N/m", "stiffness_n_per_m": k,
               **grip_figures(read_log(d / "log.mcap"), c.twin.scenario.stroke_length_m,
                              c.safety.max_linear_speed_mps)}
        row["violations"] = grip_acceptance(row)
        rows.append(row)
    return rows
