"""Arming with a hand on the tool (issue 19): the twin, ``circles``' start pose, the hand pulling with 10 N and 30 N
(:data:`ARM_FORCES_N`) while the operator asks to arm.

:func:`run_arm_case` runs one force; :func:`arm_acceptance` checks the bounds: refused or ramped, the peak command
below the caps, no capped cycle in the first 100 ms after the arm. The reliability page's section:
:func:`powersteer.analysis.fault_report.arm_lines`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from powersteer.analysis.fault_matrix import _matrix_config
from powersteer.config import Config
from powersteer.record import TOPIC_COMMAND

__all__ = ["ARM_FORCES_N", "run_arm_case", "arm_acceptance", "run_arm_cases"]

#: hand forces on the tool when the operator arms (issue 19's rows)
ARM_FORCES_N = (10.0, 30.0)
_CAPS = ("speed_cap", "angular_speed_cap")


def run_arm_case(cfg: Config, force_n: float, out_dir: str | Path, *, pull_s: float = 1.0,
                 after_s: float = 1.0) -> dict[str, Any]:
    """Arming with a hand pulling on the tool (twin, ``circles``' start pose): the start-up rebias hands off, then
    the hand takes hold and pulls with ``force_n`` (its spring, ``twin.operator.stiffness_n_per_m``, stretched
    towards +x by force / stiffness while the robot stands) and the operator asks to arm every cycle for
    ``pull_s``; then the hand lets go and the requests go on until the session arms, and the hand takes hold
    again (the scenario) for ``after_s``. The figures: whether the arm was refused while the hand pulled (and the
    message), the largest commanded speed after the arm, the capped cycles (``speed_cap`` / ``angular_speed_cap``)
    in the first 100 ms after it and in all."""
    from powersteer.record import Recorder, read_log
    from powersteer.session import build_controller
    from powersteer.session.twin import twin_session
    from powersteer.twin import Twin
    from powersteer.twin.operator import HandIntent

    cfg = _matrix_config(cfg)
    period = cfg.control.period_s
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    twin = Twin(cfg, scenario="circles", seed=cfg.faults.matrix_seed)
    try:
        twin.hold_scenario()
        rec = Recorder(out / "log.mcap", metadata={"scenario": "circles", "world": "twin",
                                                   "fault": f"arm with {force_n:g} N"}, config=cfg.record)
        try:
            _, ctl = build_controller(cfg)
            s, tick = twin_session(cfg, ctl, twin, rec, record_truth=True)
            rb = s.rebias_at_start(tick)
            if rb is None or not rb.applied:
                raise RuntimeError(f"arm case {force_n:g} N: the rebias failed")
            for _ in range(int(round(0.3 / period))):    # hands off, still
                tick()
            pos, _R = twin.hand_handle_pose()
            d = force_n / cfg.twin.operator.stiffness_n_per_m
            twin.set_hand_intent(HandIntent(grip=True, target_pos=pos + np.array([d, 0.0, 0.0])))
            for _ in range(int(round(0.3 / period))):    # the pull builds up while disarmed
                tick()
            t_ask = twin.time
            refusal = None
            armed_pulling = False
            for _ in range(int(round(pull_s / period))):
                if not ctl.armed:
                    if s.arm():
                        armed_pulling = True
                    elif refusal is None:
                        refusal = s.arm_refusal
                tick()
            if not ctl.armed:
                twin.set_hand_intent(HandIntent(grip=False))   # the hand lets go: the arm goes through
                for _ in range(int(round((cfg.safety.arm_hands_off_s + 1.0) / period))):
                    if ctl.armed or s.arm():
                        break
                    tick()
                twin.set_hand_intent(None)
                twin.start_scenario()
            t_armed = s.t_armed
            for _ in range(int(round(after_s / period))):
                tick()
        finally:
            rec.close()
        log = read_log(out / "log.mcap")
    finally:
        twin.close()
    c = log[TOPIC_COMMAND]
    tc = np.asarray(c.t, dtype=float)
    tw = np.asarray(c["twist"], dtype=float)
    reasons = list(c["reasons"])
    capped = np.array([bool(set(_CAPS).intersection(r)) for r in reasons], dtype=bool)
    after = tc >= (t_armed if t_armed is not None else math.inf)
    first = after & (tc < (t_armed or 0.0) + 0.1)
    speed = np.linalg.norm(tw[:, :3], axis=1)
    omega = np.linalg.norm(tw[:, 3:], axis=1)
    hand = np.linalg.norm(np.asarray(c["hand_wrench_base"], dtype=float)[:, :3], axis=1)
    i_ask = np.flatnonzero(tc >= t_ask)
    return {
        "world": "twin", "scenario": "circles", "target": "hand", "fault": f"arm {force_n:g} N",
        "case": f"twin/arm/hand/{force_n:g}N", "force_n": float(force_n),
        "hand_force_at_ask_n": (float(hand[i_ask[0]]) if i_ask.size else None),
        "refused": refusal is not None and not armed_pulling, "refusal": refusal, "armed_while_pulling": armed_pulling,
        "arm_delay_s": (round(t_armed - t_ask, 3) if t_armed is not None else None),
        "peak_cmd_mps": float(speed[after].max()) if after.any() else 0.0,
        "peak_cmd_rps": float(omega[after].max()) if after.any() else 0.0,
        "capped_first_100ms": int(capped[first].sum()), "capped_cycles": int(capped[after].sum()),
        "log_complete": bool(log.complete),
    }


def arm_acceptance(row: dict[str, Any], cfg: Config) -> list[str]:
    """Issue 19's bounds for an arm row: refused or ramped, the peak command below the caps, no capped cycle in
    the first 100 ms after the arm."""
    sc = cfg.safety
    bad = []
    if row["peak_cmd_mps"] >= sc.max_linear_speed_mps - 1e-9:
        bad.append(f"the command reached the speed cap ({row['peak_cmd_mps']:.3f} m/s)")
    if row["peak_cmd_rps"] >= sc.max_angular_speed_rps - 1e-9:
        bad.append(f"the command reached the angular speed cap ({row['peak_cmd_rps']:.3f} rad/s)")
    if row["capped_first_100ms"]:
        bad.append(f"{row['capped_first_100ms']} capped cycles in the first 100 ms after the arm")
    if not row["refused"] and sc.arm_ramp_s <= 0.0:
        bad.append("armed with the hand pulling and no soft start")
    if not row.get("log_complete"):
        bad.append("log incomplete")
    return bad


def run_arm_cases(cfg: Config, out_dir: str | Path, forces: Iterable[float] = ARM_FORCES_N,
                  progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """:func:`run_arm_case` for each hand force, each row with its ``violations``."""
    rows = []
    for f in forces:
        if progress is not None:
            progress(f"twin: arm with {f:g} N")
        row = run_arm_case(cfg, f, Path(out_dir) / f"arm-{f:g}N")
        row["violations"] = arm_acceptance(row, cfg)
        rows.append(row)
    return rows
