"""The summary of a recorded run: the headline figures of every metric family, from the run's tables.

:func:`summarize` reads the tables once (:func:`_read_run`), finds the windows the figures are taken over
(:func:`_find_windows`), then asks each family for its figures: motion, hand force, static noise,
release/coast, contact, drift, lag, tracking, smoothness, safety.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from powersteer.analysis.metrics._signals import _mask_window, _norm_rows, resample, speed_of
from powersteer.analysis.metrics.contact import hands_off_drift, lift_off_events
from powersteer.analysis.metrics.hand_force import hand_force_stats, hand_work
from powersteer.analysis.metrics.lag import xcorr_lag
from powersteer.analysis.metrics.noise import static_noise
from powersteer.analysis.metrics.release import coasting, hysteresis_state, release_times
from powersteer.analysis.metrics.smoothness import ldlj, sparc, tracking_error
from powersteer.config import AnalysisConfig, Config
from powersteer.record import TOPIC_COMMAND, TOPIC_ROBOT_STATE, TOPIC_TRUTH, TOPIC_WRIST_RAW

__all__ = ["LIMITER_REASONS", "SUMMARY_KEYS", "summarize"]


def _get(scenario: Any, key: str) -> Any:
    if scenario is None or isinstance(scenario, str):
        return None
    if isinstance(scenario, Mapping):
        return scenario.get(key)
    return getattr(scenario, key, None)


def _windows(value: Any) -> list[tuple[float, float]] | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.shape == (2,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2 or np.any(arr[:, 1] <= arr[:, 0]):
        raise ValueError(f"scenario windows must be (t0, t1) pairs with t1 > t0 (got {value!r})")
    return [(float(a), float(b)) for a, b in arr]


def _runs(t: np.ndarray, mask: np.ndarray, min_s: float, settle_s: float) -> list[tuple[float, float]]:
    """Contiguous True runs of ``mask`` as (t0 + settle, t1), keeping those at least ``min_s`` long."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    out = []
    for s, e in zip(starts, ends, strict=True):
        t0, t1 = t[s] + settle_s, t[e]
        if t1 - t0 >= min_s:
            out.append((float(t0), float(t1)))
    return out


def _clean(t: np.ndarray, *xs: np.ndarray) -> tuple[np.ndarray, ...]:
    """Drop samples whose time does not increase (duplicates from a stalled source)."""
    keep = np.concatenate([[True], np.diff(t) > 0]) & np.isfinite(t)
    while np.any(np.diff(t[keep]) <= 0):  # out-of-order stragglers
        tk = t[keep]
        bad = np.flatnonzero(np.diff(tk) <= 0) + 1
        keep[np.flatnonzero(keep)[bad]] = False
    return (t[keep],) + tuple(x[keep] for x in xs)


def _fnone(x: float | None, scale: float = 1.0) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(x) * scale


#: command reasons that shape a healthy command (caps and slew limit), as opposed to faults and fixtures
LIMITER_REASONS = frozenset({"speed_cap", "angular_speed_cap", "accel_cap"})



@dataclass
class _Run:
    """The tables of one recorded run and the signals every family reads, cleaned of stalled samples."""

    cmd: Any  # /control/command (None if absent or shorter than 2 rows), likewise:
    state: Any  # /robot/state
    truth: Any  # /truth (the twin only)
    wrist: Any  # /wrist/raw
    t_s: np.ndarray | None = None  # robot state: time, TCP pose (N, 6), TCP twist (N, 6)
    pose: np.ndarray | None = None
    twist: np.ndarray | None = None
    t_h: np.ndarray | None = None  # hand force (base frame, N): the truth if recorded, else the filtered input
    f_h: np.ndarray | None = None
    t_g: np.ndarray | None = None  # the twin's grip: whether the hand holds the tool at all
    grip: np.ndarray | None = None
    t_c: np.ndarray | None = None  # contact force (base frame, N): the truth if recorded, else filtered
    f_c: np.ndarray | None = None
    hands_on: np.ndarray | None = None  # on t_h: grasp/release hysteresis of |F_hand|
    in_contact: np.ndarray | None = None  # on t_h: contact/lift-off hysteresis of |F_contact|


@dataclass
class _Windows:
    static: list[tuple[float, float]] | None  # nothing moves, nobody touches
    holds: list[tuple[float, float]] | None  # probe held on the patient, hands off
    off: list[tuple[float, float]] | None  # hands off


def _read_run(log_tables: Mapping[str, Any], acfg: AnalysisConfig) -> _Run:
    def table(topic: str) -> Any:
        tb = log_tables.get(topic)
        return tb if tb is not None and len(tb) >= 2 else None

    run = _Run(table(TOPIC_COMMAND), table(TOPIC_ROBOT_STATE), table(TOPIC_TRUTH), table(TOPIC_WRIST_RAW))
    cmd, state, truth = run.cmd, run.state, run.truth
    if state is not None:
        run.t_s, run.pose, run.twist = _clean(
            np.asarray(state.t, float),
            np.asarray(state["tcp_pose"], float),
            np.asarray(state["tcp_twist"], float),
        )
    src = truth if truth is not None and "hand_wrench_base" in truth else cmd
    if src is not None and "hand_wrench_base" in src:
        run.t_h, run.f_h = _clean(np.asarray(src.t, float), np.asarray(src["hand_wrench_base"], float)[:, :3])
    # the twin records whether the hand holds the tool at all (a hand easing off below release_force_n at the
    # end of a slide still holds it and moves it): releases, grasps and hands-off drift follow it where it is
    if truth is not None and "grip" in truth:
        run.t_g, run.grip = _clean(np.asarray(truth.t, float), np.asarray(truth["grip"], bool))
    src_c = truth if truth is not None and "probe_force_base" in truth else cmd
    if src_c is not None and "probe_force_base" in src_c:
        run.t_c, run.f_c = _clean(np.asarray(src_c.t, float), np.asarray(src_c["probe_force_base"], float))
    if run.t_h is not None and run.t_h.size >= 2:
        run.hands_on = hysteresis_state(_norm_rows(run.f_h), acfg.grasp_force_n, acfg.release_force_n,
                                        initial=False)
    if run.t_c is not None and run.t_h is not None:
        fcm = resample(run.t_c, _norm_rows(run.f_c), run.t_h)
        run.in_contact = hysteresis_state(fcm, acfg.contact_force_n, acfg.lift_off_force_n, initial=False)
    return run


def _find_windows(run: _Run, scenario: Any, acfg: AnalysisConfig) -> _Windows:
    """The scenario's windows where it gives them, else found in the data (see :func:`summarize`)."""
    static_w = _windows(_get(scenario, "static_s"))
    holds_w = _windows(_get(scenario, "holds_s"))
    off_w = _windows(_get(scenario, "hands_off_s"))
    t_h, hands_on, in_contact, truth = run.t_h, run.hands_on, run.in_contact, run.truth
    if hands_on is not None:
        off_mask = ~hands_on
        if off_w is None:
            off_w = _runs(t_h, off_mask, acfg.min_window_s, acfg.window_settle_s)
        if static_w is None and run.t_s is not None:
            still = resample(run.t_s, speed_of(run.twist), t_h) < acfg.stop_speed_mps
            m = off_mask & still & (~in_contact if in_contact is not None else True)
            if truth is not None and "segment" in truth:
                # the twin labels its segments: where it has a "static" one (hands off from the start, as in
                # the tour), the noise is measured there, not after a release whose tool still rings
                tt = np.asarray(truth.t, float)
                lab = np.asarray(truth["segment"]) == "static"
                if lab.any():
                    m = m & lab[np.clip(np.searchsorted(tt, t_h, side="right") - 1, 0, tt.size - 1)]
            runs = _runs(t_h, m, acfg.min_window_s, acfg.window_settle_s)
            static_w = [max(runs, key=lambda w: w[1] - w[0])] if runs else None
        if holds_w is None and in_contact is not None:
            # a hold runs from the first contact in a hands-off window to the window's end, so the
            # lift-offs (bounces) inside it belong to it
            holds_w = []
            for w0, w1 in off_w:
                c = np.flatnonzero(in_contact & (t_h >= w0) & (t_h <= w1))
                if c.size and w1 - (t_h[c[0]] + acfg.window_settle_s) >= acfg.min_window_s:
                    holds_w.append((float(t_h[c[0]] + acfg.window_settle_s), w1))
    return _Windows(static_w, holds_w, off_w)


def _motion_figures(run: _Run) -> dict[str, Any]:
    if run.t_s is None:
        return {}
    return {"max_speed_mps": float(speed_of(run.twist).max())}


def _hand_force_figures(run: _Run) -> dict[str, Any]:
    """Mean, RMS, peak and 95th percentile of |F_hand|, and the hand's work on the robot."""
    if run.t_h is None or run.t_h.size < 2:
        return {}
    fs = hand_force_stats(run.t_h, run.f_h)
    out = {"hand_force_mean_n": fs.mean, "hand_force_rms_n": fs.rms, "hand_force_peak_n": fs.peak,
           "hand_force_p95_n": fs.p95}
    if run.t_s is not None:
        out["hand_work_j"] = hand_work(run.t_h, run.f_h, resample(run.t_s, run.twist[:, :3], run.t_h))[0]
    return out


def _static_noise_figures(run: _Run, win: _Windows, wrist_zyx: Any) -> dict[str, Any]:
    """Raw wrist force (rotated to the base frame with the home rotation) vs filtered hand force, in the
    first static window."""
    out: dict[str, Any] = {}
    if not win.static:
        return out
    w0 = win.static[0]
    if run.wrist is not None:
        tw = np.asarray(run.wrist.t, float)
        m = _mask_window(tw, w0)
        if np.count_nonzero(m) >= 2:
            base_R_sensor = Rotation.from_euler("ZYX", wrist_zyx).as_matrix()
            f_base = np.asarray(run.wrist["wrench_sensor"], float)[m, :3] @ base_R_sensor.T
            out["static_noise_raw_max_abs_n"] = static_noise(f_base).max_abs.tolist()
    if run.cmd is not None:
        tc = np.asarray(run.cmd.t, float)
        m = _mask_window(tc, w0)
        if np.count_nonzero(m) >= 2:
            fcmd = np.asarray(run.cmd["hand_wrench_base"], float)[m, :3]
            out["static_noise_filtered_max_abs_n"] = static_noise(fcmd).max_abs.tolist()
    return out


def _release_figures(run: _Run, acfg: AnalysisConfig) -> dict[str, Any]:
    """The worst coast over all releases, the speed at that release, the longest stop time."""
    t_h, t_s, twist = run.t_h, run.t_s, run.twist
    if t_h is None or t_s is None:
        return {}
    if run.grip is not None:
        t_g, grip = run.t_g, run.grip
        rel = t_g[1:][~grip[1:] & grip[:-1]]
        grasps = t_g[1:][grip[1:] & ~grip[:-1]]
    else:
        rel = release_times(t_h, run.f_h, acfg.release_force_n, acfg.grasp_force_n)
        grasps = t_h[1:][run.hands_on[1:] & ~run.hands_on[:-1]]
    dists, stops, speeds = [], [], []
    for tr in rel:
        later = grasps[grasps > tr]
        t_end = float(later[0]) if later.size else float(t_s[-1])
        if not (t_s[0] <= tr < min(t_end, t_s[-1])):
            continue
        c = coasting(t_s, twist, float(tr), acfg.stop_speed_mps, t_end)
        dists.append(c.distance_to_stop_m)
        stops.append(c.stop_time_s if math.isfinite(c.stop_time_s) else t_end - tr)
        speeds.append(float(np.interp(tr, t_s, speed_of(twist))))
    if not dists:
        return {}
    worst = int(np.argmax(dists))
    return {"coast_distance_mm": dists[worst] * 1e3, "release_speed_mps": speeds[worst],
            "stop_time_ms": max(stops) * 1e3}


def _contact_figures(run: _Run, win: _Windows, acfg: AnalysisConfig) -> dict[str, Any]:
    """Contact-force mean, σ and peak-to-peak over the holds; lift-offs in them (or over the whole run
    when there is contact but no hold)."""
    t_c, f_c, holds_w = run.t_c, run.f_c, win.holds
    out: dict[str, Any] = {}
    if t_c is None:
        return out
    if holds_w:
        m = np.zeros(t_c.shape, dtype=bool)
        for w in holds_w:
            m |= _mask_window(t_c, w)
        if np.count_nonzero(m) >= 2:
            fm = _norm_rows(f_c)[m]
            out.update(
                contact_force_mean_n=float(fm.mean()),
                contact_force_std_n=float(fm.std(ddof=1)),
                contact_force_ptp_n=float(np.ptp(fm)),
            )
        n = sum(
            lift_off_events(t_c, f_c, acfg.contact_force_n, acfg.lift_off_force_n, w).size
            for w in holds_w
        )
        out["lift_off_events"] = int(n)
    elif np.any(_norm_rows(f_c) >= acfg.contact_force_n):
        out["lift_off_events"] = int(lift_off_events(t_c, f_c, acfg.contact_force_n, acfg.lift_off_force_n).size)
    return out


def _drift_figures(run: _Run, win: _Windows, scenario: Any, acfg: AnalysisConfig) -> dict[str, Any]:
    """The worst hands-off drift (in the twin's grip-free windows where it records them)."""
    drift_w = win.off
    if _get(scenario, "hands_off_s") is None and run.grip is not None:
        drift_w = _runs(run.t_g, ~run.grip, acfg.min_window_s, acfg.window_settle_s)
    if not drift_w or run.t_s is None:
        return {}
    t_s, pose = run.t_s, run.pose
    drifts = [hands_off_drift(t_s, pose, w) for w in drift_w if np.count_nonzero(_mask_window(t_s, w))]
    return {"hands_off_drift_mm": max(drifts) * 1e3} if drifts else {}


def _lag_figures(run: _Run, acfg: AnalysisConfig) -> dict[str, Any]:
    """Lag of the filtered hand force behind the truth (twin runs whose hand force moves)."""
    if (
        run.truth is None
        or run.cmd is None
        or run.t_h is None
        or not np.max(np.std(run.f_h, axis=0)) >= acfg.lag_min_force_std_n
    ):
        return {}
    tc, fcmd = _clean(np.asarray(run.cmd.t, float), np.asarray(run.cmd["hand_wrench_base"], float)[:, :3])
    try:
        return {"phase_lag_ms": _fnone(xcorr_lag(run.t_h, run.f_h, tc, fcmd, acfg.max_lag_s), 1e3)}
    except ValueError:
        return {}


def _tracking_figures(run: _Run) -> dict[str, Any]:
    if run.cmd is None or run.t_s is None:
        return {}
    tc, vc = _clean(np.asarray(run.cmd.t, float), np.asarray(run.cmd["twist"], float)[:, :3])
    if tc.size < 2:
        return {}
    rms, mx = tracking_error(tc, vc, resample(run.t_s, run.twist[:, :3], tc))
    return {"velocity_tracking_rms_mps": rms, "velocity_tracking_max_mps": mx}


def _smoothness_figures(run: _Run, acfg: AnalysisConfig) -> dict[str, Any]:
    """SPARC and LDLJ of the speed over the longest hands-on movement."""
    if run.hands_on is None or run.t_s is None:
        return {}
    runs = _runs(run.t_h, run.hands_on, acfg.min_window_s, 0.0)
    if not runs:
        return {}
    w = max(runs, key=lambda r: r[1] - r[0])
    t_s, twist = run.t_s, run.twist
    m = _mask_window(t_s, w)
    if not (np.count_nonzero(m) >= 5 and speed_of(twist[m]).max() > acfg.stop_speed_mps):
        return {}
    s = speed_of(twist[m])
    return {
        "sparc": sparc(t_s[m], s, fc_hz=acfg.sparc_cutoff_hz, amp_threshold=acfg.sparc_amp_threshold,
                       pad_level=acfg.sparc_pad_level),
        "ldlj": ldlj(t_s[m], s),
    }


def _safety_figures(run: _Run) -> dict[str, Any]:
    """Onsets of every command reason but the fixtures and the shaping limits; cycles in those limits."""
    cmd = run.cmd
    if cmd is None or "reasons" not in cmd:
        return {}
    counts: dict[str, int] = {}
    cycles: dict[str, int] = {}
    prev: set[str] = set()
    for rs in cmd["reasons"]:
        cur = set(rs) if isinstance(rs, list | tuple | np.ndarray) else set()
        for r in cur - prev:
            if r not in ("fixture", "not_armed") and r not in LIMITER_REASONS:
                counts[r] = counts.get(r, 0) + 1
        for r in cur & LIMITER_REASONS:
            cycles[r] = cycles.get(r, 0) + 1
        prev = cur
    return {"safety_events": counts, "limiter_cycles": cycles}


#: every key :func:`summarize` returns, in order (None where a figure does not apply to the run)
SUMMARY_KEYS = (
    "static_noise_raw_max_abs_n",
    "static_noise_filtered_max_abs_n",
    "hand_force_mean_n",
    "hand_force_rms_n",
    "hand_force_peak_n",
    "hand_force_p95_n",
    "hand_work_j",
    "max_speed_mps",
    "coast_distance_mm",
    "release_speed_mps",
    "stop_time_ms",
    "contact_force_mean_n",
    "contact_force_std_n",
    "contact_force_ptp_n",
    "lift_off_events",
    "hands_off_drift_mm",
    "phase_lag_ms",
    "velocity_tracking_rms_mps",
    "velocity_tracking_max_mps",
    "sparc",
    "ldlj",
    "safety_events",
    "limiter_cycles",
)


def summarize(
    log_tables: Mapping[str, Any], scenario: Any = None, *, config: Config | AnalysisConfig | None = None
) -> dict[str, Any]:
    """Headline metrics of one recorded run (``read_log`` output), for ``powersteer sim``.

    Physical quantities come from ``/truth`` when present (the twin), else from the measurements
    (``/control/command`` filtered forces, ``/robot/state``). ``scenario`` may be a name (str) or a
    mapping/object with optional windows, each a (t0, t1) pair or a list of them (s, log time):
    ``static_s`` (nothing moves, nobody touches: static noise), ``holds_s`` (probe held on the
    patient, hands off: contact stability, lift-offs), ``hands_off_s`` (drift). Windows not given are
    found in the data with the thresholds of :class:`AnalysisConfig`: hands off = |F_hand| below
    ``release_force_n`` (back on above ``grasp_force_n``); in contact = |F_probe| ≥ ``contact_force_n``
    (off below ``lift_off_force_n``); still = |v| < ``stop_speed_mps``.

    Keys (None where a metric does not apply to the run):
    ``static_noise_raw_max_abs_n`` / ``static_noise_filtered_max_abs_n``: [x, y, z] max |F − mean| in
    the static window, raw wrist force rotated to the base frame with the home rotation
    (``frames.wrist_zyx_rad``) vs filtered hand force; ``hand_force_mean_n``, ``hand_force_rms_n``,
    ``hand_force_peak_n``, ``hand_force_p95_n``, ``hand_work_j``; ``max_speed_mps``;
    ``coast_distance_mm`` (∫|v|dt from the release — the twin's grip let go where ``/truth`` records it,
    else the hand force falling below ``release_force_n`` — until the robot stops: slow drift afterwards is
    ``hands_off_drift_mm``'s), ``release_speed_mps`` (the TCP speed at that release) and ``stop_time_ms``:
    the worst over all releases (stop time and distance
    run to the release window's end when the robot never dropped below the stop speed in it);
    ``contact_force_mean_n``, ``contact_force_std_n``, ``contact_force_ptp_n`` over the holds;
    ``lift_off_events``: count in the holds (over the whole run when there is contact but no hold);
    ``hands_off_drift_mm``: worst over hands-off windows (where ``/truth`` records the twin's ``grip``:
    the windows in which the hand does not hold the tool); ``phase_lag_ms``: filtered behind true hand
    force by cross-correlation (twin runs with motion only); ``velocity_tracking_rms_mps``,
    ``velocity_tracking_max_mps``; ``sparc`` and ``ldlj`` of the speed in the longest hands-on run;
    ``safety_events``: {reason: number of onsets} for every command reason except ``fixture``,
    ``not_armed`` and the shaping limits; ``limiter_cycles``: {reason: number of cycles} for those limits
    (``LIMITER_REASONS``: the speed caps and the acceleration cap, which shape a healthy command; their
    onsets alone would not tell a one-cycle clip from a held limit).
    """
    if isinstance(config, Config):
        acfg, wrist_zyx = config.analysis, config.frames.wrist_zyx_rad
    else:
        acfg = config if config is not None else AnalysisConfig()
        wrist_zyx = Config().frames.wrist_zyx_rad
    out: dict[str, Any] = dict.fromkeys(SUMMARY_KEYS)
    out["scenario"] = scenario if isinstance(scenario, str) else _get(scenario, "name")
    run = _read_run(log_tables, acfg)
    win = _find_windows(run, scenario, acfg)
    for figures in (
        _motion_figures(run),
        _hand_force_figures(run),
        _static_noise_figures(run, win, wrist_zyx),
        _release_figures(run, acfg),
        _contact_figures(run, win, acfg),
        _drift_figures(run, win, scenario, acfg),
        _lag_figures(run, acfg),
        _tracking_figures(run),
        _smoothness_figures(run, acfg),
        _safety_figures(run),
    ):
        out.update(figures)
    for k, v in out.items():
        if isinstance(v, float) and not math.isfinite(v):
            out[k] = None
    return out
