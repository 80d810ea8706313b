"""The fault matrix (issue 8): every fault, its detection, the stop, the peaks after it, and the log.

Two worlds:

* **twin** (:func:`run_twin_case`): every :data:`~powersteer.faults.FAULT_KINDS` fault × every target it
  applies to × the ``circles`` (moving in air) and ``palpation`` (pressing the phantom) scenarios, injected by a
  :class:`~powersteer.faults.FaultWorld` around the in-process twin: the seed's start-up (rebias, arm), the
  scenario, the fault at ``faults.matrix_onset_<scenario>_s`` for the rest of the run
  (``faults.matrix_observe_s``), recorded to MCAP;
* **emulated** (:func:`powersteer.analysis.fault_emulated.run_emulated_cases`): the wire-level faults — garbage
  bursts, truncated frames, TCP and serial disconnects, NaN on the wire, an RTDE stall, a protective stop —
  injected with the emulators' own hooks into one ``powersteer run`` session (its hardware driver passed in:
  :class:`~powersteer.hardware.RunSession`) against :class:`~powersteer.emulators.system_process.
  EmulatedSystemProcess`, one after the other, each followed by a re-arm.

Each case's figures come from its MCAP log, read back after the run (:func:`figures`):

``detect_ms``      onset → the first cycle whose command carries a fault reason (``FAULT_REASONS``,
                   ``PROBE_STALE``); ``sample_to_detect_ms``: the first faulty sample's arrival → that cycle
                   (0 = the same cycle, "at once"); ``missed_to_detect_ms`` (dropout, stale, delay): the moment the
                   first sample failed to come (the last one's arrival before the onset + the sensor's period:
                   before it no reader can tell a dropout from the ordinary wait) → that cycle;
``cycles_to_zero`` the detection cycle counted as 1, up to the first exactly-zero command;
``zero_ms``        onset → that zero command;
``v_onset_mps``    commanded speed just before the onset; ``peak_cmd_mps`` the largest commanded speed after it;
``peak_tcp_mps``   the largest measured TCP speed after the onset (twin: from the ground-truth pose);
``peak_force_n``   the largest contact force after the onset (twin ground truth);
``max_cmd_mps`` / ``max_accel_mps2``  over the whole run: the largest commanded speed and the largest change of
                   the commanded linear velocity per cycle divided by the period, on cycles without
                   ``FAULT_STOP`` (the stop ramp is allowed to brake harder, by design: ``core.safety``);
``log_complete``   the file has its footer and every cycle's command and every delivered sample is in it.

:func:`acceptance` checks a row against issue 8's bounds. Beside the matrix: arming with a hand on the tool
(:mod:`powersteer.analysis.fault_arm`), stiff grips (:mod:`powersteer.analysis.fault_grip`), the breathing patient
(:mod:`powersteer.analysis.fault_breathing`); :mod:`powersteer.analysis.fault_report` writes
``docs/reliability.md`` from all of their rows.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from powersteer.config import Config
from powersteer.core.types import FAULT_REASONS, Reason
from powersteer.faults import FAULT_KINDS, Fault, FaultWorld
from powersteer.record import TOPIC_COMMAND, TOPIC_PROBE_RAW, TOPIC_ROBOT_STATE, TOPIC_TRUTH, TOPIC_WRIST_RAW

__all__ = ["twin_cases", "run_twin_fault", "run_twin_case", "figures", "acceptance", "run_matrix",
           "run_normal_operation", "QUICK_TWIN_CASES", "SCENARIOS", "NORMAL_SCENARIOS", "EMULATED_OVERRIDES"]

SCENARIOS = ("circles", "palpation")

#: the CI subset: one of each detection path
QUICK_TWIN_CASES = (
    ("circles", "wrist", "dropout"),
    ("circles", "wrist", "nan"),
    ("circles", "wrist", "saturation"),
    ("circles", "robot", "rtde_stall"),
    ("circles", "robot", "protective_stop"),
    ("circles", "wrist", "bias_jump"),
    ("circles", "probe", "bias_jump"),
    ("palpation", "probe", "dropout"),
    ("palpation", "probe", "saturation"),
)

_DETECT = frozenset(FAULT_REASONS | {Reason.PROBE_STALE})
_DETECT_VALUES = frozenset(r.value for r in _DETECT)
_DROPOUT_KINDS = ("dropout", "stale", "delay")
_AT_ONCE_KINDS = ("nan", "inf", "saturation")


#: the loaded shared test machine's scheduling gaps (10-25 ms) need wider stale thresholds than a real-time host
EMULATED_OVERRIDES = ("safety.wrist_stale_s=0.1", "safety.probe_stale_s=0.2", "run.rate_tolerance=0.4")


def twin_cases(quick: bool = False) -> list[tuple[str, str, str]]:
    """(scenario, target, kind) of every twin case (or of the quick subset)."""
    if quick:
        return list(QUICK_TWIN_CASES)
    return [(sc, target, kind) for sc in SCENARIOS for kind, targets in FAULT_KINDS.items() for target in targets]


def _matrix_config(cfg: Config) -> Config:
    return cfg.model_copy(update={"bias": cfg.bias.model_copy(update={"samples": cfg.faults.matrix_bias_samples})})


# ------------------------------------------------------------------------------------------------ twin
def _twin_start(cfg: Config, twin: Any, recorder: Any, wrap_world: Any, what: str,
                observe: Callable[[Any], None] | None = None) -> tuple[Any, Callable]:
    """The run session on ``twin`` (the controller built from ``cfg``), rebiased at home and armed; its cycle
    (``observe(command)`` after each, start-up included) and the session."""
    from powersteer.session import build_controller
    from powersteer.session.twin import twin_session

    _, ctl = build_controller(cfg)
    s, raw = twin_session(cfg, ctl, twin, recorder, wrap_world=wrap_world, record_truth=recorder is not None)

    def tick() -> Any:
        cmd = raw()
        if observe is not None:
            observe(cmd)
        return cmd

    rb = s.rebias_at_start(tick)
    if rb is None or not rb.applied or not s.arm_when_hands_off(tick):
        raise RuntimeError(f"{what}: the start-up failed ({rb.message if rb is not None else 'rebias timed out'})")
    return s, tick


def run_twin_fault(cfg: Config, scenario: str, out_dir: str | Path, label: str, what: str, onset_s: float,
                   seconds: float | None, kind: str | None, target: str) -> tuple[Any, float, list, Any]:
    """One fault run on the twin, recorded to ``out_dir/log.mcap`` (metadata ``fault``: ``label``): rebias and arm
    at home, start ``scenario``, inject ``Fault(kind, target)`` ``onset_s`` after its start (``kind`` None: no
    fault), run ``seconds`` in all (None: the scenario's length); ``what`` names the case in a start-up failure.
    Returns the log, the onset's twin time, the fault world's history and the loop's stats."""
    from powersteer.record import Recorder, read_log
    from powersteer.twin import Twin

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "log.mcap"
    twin = Twin(cfg, scenario=scenario, seed=cfg.faults.matrix_seed)
    try:
        twin.hold_scenario()
        rec = Recorder(path, metadata={"scenario": scenario, "world": "twin", "fault": label}, config=cfg.record)
        box: dict[str, FaultWorld] = {}

        def wrap(w: Any) -> FaultWorld:
            box["w"] = FaultWorld(w, cfg, clock=lambda: twin.time)
            return box["w"]

        try:
            s, tick = _twin_start(cfg, twin, rec, wrap, what)
            world, loop = box["w"], s.loop
            world.on_event = loop.event
            twin.start_scenario()
            t_onset = twin.time + onset_s
            if kind is not None:
                world.inject(Fault(kind, target, start_s=t_onset))
            for _ in range(int(round((twin.duration if seconds is None else seconds) / cfg.control.period_s))):
                tick()
        finally:
            rec.close()
        return read_log(path), t_onset, world.history, loop.stats
    finally:
        twin.close()


def run_twin_case(cfg: Config, scenario: str, target: str, kind: str | None, out_dir: str | Path) -> dict[str, Any]:
    """One twin case (``kind`` None: the same run without a fault, the baseline); returns its figures."""
    if scenario not in SCENARIOS:
        raise ValueError(f"fault matrix scenario {scenario!r}: choose one of {', '.join(SCENARIOS)}")
    cfg = _matrix_config(cfg)
    fc = cfg.faults
    onset = getattr(fc, f"matrix_onset_{scenario}_s")
    log, t_onset, history, stats = run_twin_fault(cfg, scenario, out_dir, f"{target} {kind}",
                                                  f"fault matrix {scenario}/{target}/{kind}", onset,
                                                  onset + fc.matrix_observe_s, kind, target)
    delivered = {"wrist": stats.wrist_samples, "probe": stats.probe_samples}
    on = [t for t, _c, text in history if text.startswith("fault on")]
    row = figures(log, cfg, on[0] if on else t_onset, target, kind, cycles=stats.cycles, delivered=delivered)
    row.update({"world": "twin", "scenario": scenario, "target": target, "fault": kind or "none",
                "case": f"twin/{scenario}/{target}/{kind or 'none'}"})
    return row


# ------------------------------------------------------------------------------------------------ figures
def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def figures(log: Any, cfg: Config, t_onset: float, target: str, kind: str | None, *, cycles: int | None = None,
            delivered: dict[str, int] | None = None, t_end: float | None = None) -> dict[str, Any]:
    """The figures of one case from its log (see the module docstring); ``t_end`` closes the window."""
    period = cfg.control.period_s
    c = log[TOPIC_COMMAND]
    tc = np.asarray(c.t, dtype=float)
    tw = np.asarray(c["twist"], dtype=float)
    reasons = list(c["reasons"])
    if t_end is None:
        t_end = math.inf
    win = (tc >= t_onset) & (tc <= t_end)
    speed = np.linalg.norm(tw[:, :3], axis=1)
    detected = np.array([bool(_DETECT_VALUES.intersection(r)) for r in reasons], dtype=bool)
    fstop = np.array(["fault_stop" in r for r in reasons], dtype=bool)
    # cycles whose braking is exempt from the slew limit by design: the fault-stop ramp, and the probe-force
    # limit removing motion into the patient after the slew limit (core.safety)
    brake = fstop | np.array(["probe_force_limit" in r for r in reasons], dtype=bool)
    row: dict[str, Any] = {}

    i_det = _first(win & detected)
    before = np.flatnonzero(tc < t_onset)
    row["v_onset_mps"] = float(speed[before[-1]]) if before.size else None
    # faults already present in the half second before the onset (a clean baseline has none)
    pre = np.flatnonzero((tc < t_onset) & (tc >= t_onset - 0.5))
    row["faults_before"] = sorted({x for i in pre for x in reasons[i] if x in _DETECT_VALUES})
    if i_det is None:
        row.update(detected_as=None, detect_ms=None, sample_to_detect_ms=None, sample_to_detect_cycles=None,
                   missed_to_detect_ms=None, latched=False,
                   cycles_to_zero=None, zero_ms=None)
    else:
        row["detected_as"] = sorted(set(reasons[i_det]) & _DETECT_VALUES)
        row["detect_ms"] = round(float(tc[i_det] - t_onset) * 1e3, 3)
        row["latched"] = bool(fstop[i_det])
        zero = np.flatnonzero((np.arange(len(tc)) >= i_det) & win & np.all(tw == 0.0, axis=1))
        if zero.size:
            row["cycles_to_zero"] = int(zero[0] - i_det + 1)
            row["zero_ms"] = round(float(tc[zero[0]] - t_onset) * 1e3, 3)
        else:
            row["cycles_to_zero"] = None
            row["zero_ms"] = None
        row["sample_to_detect_ms"] = None
        row["sample_to_detect_cycles"] = None
        row["missed_to_detect_ms"] = None
        topic = {"wrist": TOPIC_WRIST_RAW, "probe": TOPIC_PROBE_RAW}.get(target)
        if topic is not None and topic in log and kind in _DROPOUT_KINDS:
            ts = np.asarray(log[topic].t, dtype=float)
            last = ts[ts <= t_onset]
            if last.size:
                rate = cfg.sensors.wrist_rate_hz if target == "wrist" else cfg.sensors.probe_rate_hz
                due = float(last[-1]) + 1.0 / rate
                row["missed_to_detect_ms"] = round(max(float(tc[i_det]) - due, 0.0) * 1e3, 3)
        if topic is not None and topic in log and kind in _AT_ONCE_KINDS:
            raw = log[topic]
            ts = np.asarray(raw.t, dtype=float)
            vals = np.asarray(raw["wrench_sensor" if target == "wrist" else "force_sensor"], dtype=float)
            rng = (np.array([cfg.safety.wrist_range_n] * 3 + [cfg.safety.wrist_range_nm] * 3) if target == "wrist"
                   else np.full(3, cfg.safety.probe_range_n))
            faulty = ~np.isfinite(vals).all(axis=1) if kind != "saturation" else (np.abs(vals) >= rng).any(axis=1)
            # the first faulty sample after the onset, logged at its arrival time
            k = _first(faulty & (ts >= t_onset - period))
            if k is not None:
                row["sample_to_detect_ms"] = round(max(float(tc[i_det] - ts[k]), 0.0) * 1e3, 3)
                # "at once": the cycles that were given the bad sample (or a newer one) before the detecting one
                # (0 = the first cycle to receive it detected it). The command log names the newest sample each
                # cycle was given; a reader stamps a sample at its arrival and publishes it a moment later, so a
                # cycle that starts in between still has the previous one (emulated: ~0.3 ms of a 2 ms cycle)
                seq_field = "wrist_seq" if target == "wrist" else "probe_seq"
                if seq_field in c.fields:
                    given = np.asarray(c[seq_field], dtype=np.int64) >= int(np.asarray(raw["seq"])[k])
                    row["sample_to_detect_cycles"] = int(np.count_nonzero(given & (tc < tc[i_det])))
                else:   # a log without the field: the cycles that started after the sample's arrival stamp
                    row["sample_to_detect_cycles"] = int(np.count_nonzero((tc > ts[k]) & (tc < tc[i_det])))
    row["peak_cmd_mps"] = float(speed[win].max()) if win.any() else None
    # measured TCP speed: the twin's ground-truth pose if recorded, else the robot state's twist
    tr = log.get(TOPIC_TRUTH)
    if tr is not None and len(tr) > 1:
        tt = np.asarray(tr.t, dtype=float)
        pos = np.asarray(tr["tcp_pose"], dtype=float)[:, :3]
        vt = np.linalg.norm(np.diff(pos, axis=0), axis=1) / np.maximum(np.diff(tt), 1e-9)
        m = (tt[1:] >= t_onset) & (tt[1:] <= t_end)
        row["peak_tcp_mps"] = float(vt[m].max()) if m.any() else None
        fp = np.linalg.norm(np.asarray(tr["probe_force_base"], dtype=float), axis=1)
        m = (tt >= t_onset) & (tt <= t_end)
        row["peak_force_n"] = float(fp[m].max()) if m.any() else None
        row["force_onset_n"] = float(fp[tt < t_onset][-1]) if (tt < t_onset).any() else None
    else:
        st = log.get(TOPIC_ROBOT_STATE)
        if st is not None and len(st):
            ts = np.asarray(st.t, dtype=float)
            v = np.linalg.norm(np.asarray(st["tcp_twist"], dtype=float)[:, :3], axis=1)
            m = (ts >= t_onset) & (ts <= t_end) & np.isfinite(v)
            row["peak_tcp_mps"] = float(v[m].max()) if m.any() else None
        else:
            row["peak_tcp_mps"] = None
        row["peak_force_n"] = None
        row["force_onset_n"] = None
    # caps over the whole run
    row["max_cmd_mps"] = float(speed.max()) if speed.size else 0.0
    w = np.linalg.norm(tw[:, 3:], axis=1)
    row["max_cmd_rps"] = float(w.max()) if w.size else 0.0
    if len(tc) > 1:
        dv = np.linalg.norm(np.diff(tw[:, :3], axis=0), axis=1) / period
        dw = np.linalg.norm(np.diff(tw[:, 3:], axis=0), axis=1) / period
        healthy = ~brake[1:]
        row["max_accel_mps2"] = float(dv[healthy].max()) if healthy.any() else 0.0
        row["max_ang_accel_rps2"] = float(dw[healthy].max()) if healthy.any() else 0.0
        # speed increases are bounded everywhere (a stop ramp only ever brakes)
        row["max_speedup_mps2"] = float(max(np.diff(speed).max(), 0.0) / period)
    else:
        row["max_accel_mps2"] = row["max_ang_accel_rps2"] = row["max_speedup_mps2"] = 0.0
    # the log
    n_cmd = len(c)
    complete = bool(getattr(log, "complete", False))
    if cycles is not None:
        complete = complete and n_cmd == cycles
    if delivered is not None:
        for role, topic in (("wrist", TOPIC_WRIST_RAW), ("probe", TOPIC_PROBE_RAW)):
            got = len(log[topic]) if topic in log else 0
            complete = complete and got == delivered.get(role, 0)
    row["log_complete"] = complete
    row["log_commands"] = n_cmd
    return row


# ------------------------------------------------------------------------------------------------ acceptance
def _or_inf(x: float | None) -> float:
    return math.inf if x is None else x


def acceptance(row: dict[str, Any], cfg: Config) -> list[str]:
    """Issue 8's bounds that ``row`` violates (empty: all met)."""
    sc, fc = cfg.safety, cfg.faults
    bad: list[str] = []
    eps = 1e-9
    if row.get("latched") and (row.get("cycles_to_zero") is None
                               or row["cycles_to_zero"] > sc.fault_stop_cycles):
        bad.append(f"command not zero within {sc.fault_stop_cycles} cycles of detection "
                   f"({row.get('cycles_to_zero')})")
    kind, target = row.get("fault"), row.get("target")
    if kind in _DROPOUT_KINDS and row.get("world") == "twin":
        limit = fc.matrix_max_detect_dropout_s if target != "probe" else \
            sc.probe_stale_s + 1.0 / cfg.sensors.probe_rate_hz
        if row.get("detect_ms") is None or row["detect_ms"] > limit * 1e3 + eps:
            bad.append(f"{target} {kind} detected after {row.get('detect_ms')} ms (bound {limit * 1e3:g} ms)")
        m = row.get("missed_to_detect_ms")
        if m is not None and m > fc.matrix_max_detect_dropout_s * 1e3 + eps:
            bad.append(f"{target} {kind} detected {m} ms after the first sample failed to come (bound "
                       f"{fc.matrix_max_detect_dropout_s * 1e3:g} ms)")
    if kind == "rtde_stall" and row.get("world") == "twin":
        limit = sc.robot_stale_s + cfg.control.period_s
        if row.get("detect_ms") is None or row["detect_ms"] > limit * 1e3 + eps:
            bad.append(f"robot state stall detected after {row.get('detect_ms')} ms (bound {limit * 1e3:g} ms)")
    if kind == "frozen" and target == "wrist" and row.get("world") == "twin" and \
            (row.get("v_onset_mps") or 0) > sc.frozen_min_speed_mps:
        limit = (sc.frozen_samples + 1) / cfg.sensors.wrist_rate_hz
        if sc.frozen_samples and (row.get("detect_ms") is None or row["detect_ms"] > limit * 1e3 + eps):
            bad.append(f"{target} frozen detected after {row.get('detect_ms')} ms (bound {limit * 1e3:g} ms)")
    if kind in _AT_ONCE_KINDS:
        if row.get("detect_ms") is None:
            bad.append(f"{target} {kind} not detected")
        elif row.get("sample_to_detect_cycles") is not None and row["sample_to_detect_cycles"] > 0:
            bad.append(f"{target} {kind}: {row['sample_to_detect_cycles']} cycle(s) received the first bad sample "
                       f"without detecting it ({row['sample_to_detect_ms']} ms after its arrival; not at once)")
    if row["max_cmd_mps"] > sc.max_linear_speed_mps + eps:
        bad.append(f"commanded speed {row['max_cmd_mps']:.4f} m/s above the cap {sc.max_linear_speed_mps}")
    if row["max_cmd_rps"] > sc.max_angular_speed_rps + eps:
        bad.append(f"commanded angular speed {row['max_cmd_rps']:.4f} rad/s above the cap")
    if row["max_accel_mps2"] > sc.max_linear_accel_mps2 * (1 + 1e-6) + eps:
        bad.append(f"commanded acceleration {row['max_accel_mps2']:.3f} m/s² above the cap {sc.max_linear_accel_mps2}")
    if row["max_ang_accel_rps2"] > sc.max_angular_accel_rps2 * (1 + 1e-6) + eps:
        bad.append(f"commanded angular acceleration {row['max_ang_accel_rps2']:.3f} rad/s² above the cap")
    if row["max_speedup_mps2"] > sc.max_linear_accel_mps2 * (1 + 1e-6) + eps:
        bad.append(f"commanded speed-up {row['max_speedup_mps2']:.3f} m/s² above the cap")
    fmax = sc.probe_force_limit_n * (1.0 + fc.matrix_force_margin)
    if row.get("peak_force_n") is not None and row["peak_force_n"] > fmax:
        bad.append(f"contact force {row['peak_force_n']:.2f} N above {fmax:.1f} N")
    if not row.get("log_complete"):
        bad.append("log incomplete")
    return bad


# ------------------------------------------------------------------------------------------------ no false alarms
#: the twin scenarios normal operation is checked on (issue 8: no fault test may trip in them)
NORMAL_SCENARIOS = ("circles", "stroke", "release", "palpation", "scan", "stiff-grip", "tour")


def run_normal_operation(cfg: Config, scenarios: Iterable[str] = NORMAL_SCENARIOS,
                         progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Each twin scenario with ``cfg`` as given (no fault): the reason onsets of its commands, split into faults and
    limits, and the sensor jump test's record (candidates, the largest harmless residual change, the largest torque
    change of a hand step that only the torque test told from a jump)."""
    rows = []
    for sc in scenarios:
        if progress is not None:
            progress(f"normal operation: {sc}")
        try:
            rows.append(_normal_one(cfg, sc))
        except Exception as exc:  # noqa: BLE001 - reported in the table, not hidden
            rows.append({"scenario": sc, "error": f"{type(exc).__name__}: {exc}"})
    return rows


def _normal_one(cfg: Config, sc: str) -> dict[str, Any]:
    from powersteer.twin import Twin

    period = cfg.control.period_s
    fault_values = {r.value for r in _DETECT}
    twin = Twin(cfg, scenario=sc, seed=cfg.faults.matrix_seed)
    try:
        twin.hold_scenario()
        onsets: dict[str, int] = {}
        prev: set[str] = set()

        def count(cmd: Any) -> None:
            nonlocal prev
            cur = {str(getattr(r, "value", r)) for r in (cmd.reasons if cmd is not None else ())}
            for r in cur - prev:
                if r not in ("fixture", "not_armed"):
                    onsets[r] = onsets.get(r, 0) + 1
            prev = cur

        s, tick = _twin_start(cfg, twin, None, None, f"normal operation {sc}", count)
        loop, ctl = s.loop, s.controller
        onsets.clear()
        twin.start_scenario()
        for _ in range(int(round(twin.duration / period))):
            tick()
        sup = ctl.safety
        js = cfg.safety
        saved = [e for e in sup.jump_log if e[1] == "wrist_jump" and e[3] > js.jump_release_n
                 and e[2] > js.jump_persist_n and not e[5]]
        # each hand step's torque change as a fraction of its threshold (1 would be a false alarm)
        ratio = [e[4] / (js.jump_torque_nm + js.jump_grip_tol_m * e[2]) for e in saved]
        probe_changes = [e[2] for e in sup.jump_log if e[1] == "probe_jump" and not e[5]]
        return {
            "scenario": sc, "seconds": round(twin.duration, 3), "cycles": loop.stats.cycles,
            "faults": {k: v for k, v in sorted(onsets.items()) if k in fault_values or k == "fault_stop"},
            "limits": {k: v for k, v in sorted(onsets.items()) if k not in fault_values and k != "fault_stop"},
            "jump_candidates": sup.jump_candidates,
            "jump_hand_steps": len(saved),
            "jump_hand_step_max_torque_nm": max(e[4] for e in saved) if saved else None,
            "jump_hand_step_max_ratio": round(max(ratio), 3) if ratio else None,
            "jump_probe_max_change_n": max(probe_changes) if probe_changes else None,
            "jump_max_benign_change_n": sup.jump_max_benign_n,
        }
    finally:
        twin.close()


# ------------------------------------------------------------------------------------------------ all of it
def run_matrix(cfg: Config, out_dir: str | Path, *, quick: bool = False,
               cases: Iterable[tuple[str, str, str]] | None = None,
               progress: Callable[[str], None] | None = None,
               run_emulated: Callable[..., list[dict[str, Any]]] | None = None,
               run_breathing: Callable[..., list[dict[str, Any]]] | None = None,
               run_arm: Callable[..., list[dict[str, Any]]] | None = None) -> list[dict[str, Any]]:
    """Every twin case (or the quick subset), then, given ``run_emulated(cfg, out_dir, quick=, progress=)`` (the
    emulated subset: :func:`~powersteer.analysis.fault_emulated.run_emulated_cases` over the hardware driver), its
    rows; given ``run_breathing(cfg, out_dir, progress=)`` (the breathing patient's rows,
    :func:`~powersteer.analysis.fault_breathing.run_breathing_cases`) and ``run_arm(cfg, out_dir, progress=)``
    (arming with a hand on the tool, :func:`~powersteer.analysis.fault_arm.run_arm_cases`), their rows (the full
    matrix only); each row with its ``violations``."""
    out = Path(out_dir)
    rows = []
    for sc, target, kind in (cases if cases is not None else twin_cases(quick)):
        if progress is not None:
            progress(f"twin: {sc} {target} {kind}")
        row = run_twin_case(cfg, sc, target, kind, out / "twin" / f"{sc}-{target}-{kind}")
        row["violations"] = acceptance(row, cfg)
        rows.append(row)
    if run_breathing is not None and cases is None and not quick:
        # the breathing patient under the contact-force hold (issue 13): each row with its violations
        rows.extend(run_breathing(cfg, out / "twin", progress=progress))
    if run_arm is not None and cases is None:   # arming with a hand on the tool (issue 19)
        rows += run_arm(cfg, out / "twin", progress=progress)
    if run_emulated is not None:
        for row in run_emulated(cfg, out / "emulated", quick=quick, progress=progress):
            row["violations"] = acceptance(row, cfg)
            rows.append(row)
    return rows
