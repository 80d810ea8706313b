"""``docs/reliability.md`` (``powersteer faults``): the fault matrix's bounds and table, which rows meet which bound,
what no input check can see, the sensor jump test's reach, normal operation without false alarms, arming with a
hand on the tool, stiff grips and the long fuzz run's counts (:func:`render_markdown`, :func:`fuzz_summary`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from powersteer.analysis.fault_arm import arm_acceptance
from powersteer.analysis.fault_grip import GRIP_BAND_HZ
from powersteer.analysis.fault_matrix import _AT_ONCE_KINDS, _DROPOUT_KINDS, EMULATED_OVERRIDES, _or_inf, acceptance
from powersteer.config import Config

__all__ = ["render_markdown", "fuzz_summary", "grip_lines", "arm_lines"]


def _f(x: Any, nd: int = 1, scale: float = 1.0) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "**NO**"
    if isinstance(x, float):
        return f"{x * scale:.{nd}f}"
    if isinstance(x, list):
        return ", ".join(map(str, x)) or "—"
    return str(x)


#: faults no input check can see in a case, and why (rendered under "Not detected")
_UNDETECTABLE = {
    "twin/circles/probe/disagree": "in air the probe reads only its noise; a fifth of it is still about zero, so "
    "there is nothing to disagree about (and nothing the contact logic uses: the robot is unaffected)",
    "twin/palpation/probe/disagree": "the probe's drop starts together with a larger step of the twin hand's "
    "push at the same instant, so the step is put on the wrist, which moved as a hand at the grip moves it; an "
    "under-reading probe shrinks the contact compensation, so the hand estimate and the push fall: harmless here",
    "emulated/circles/probe/disconnect": "the reader reconnected (1 reconnect) within the probe_stale_s the shared "
    "test machine needs (200 ms, EMULATED_OVERRIDES), so the probe never went stale; in air a stale probe is only a "
    "degradation anyway (it disables contact compensation and the fixture)",
    "emulated/circles/robot/protective_stop": "not by the supervisor: the UR controller refused the next speedL and "
    "powersteer run ended at once (exit code 3, 'stop: ur: ... refused speedL ... PROTECTIVE_STOP' in the log), "
    "so the only command after the onset is the final speedStop (recorded as a zero command); the robot's own "
    "protective stop holds it. When the robot state shows the stop before a speedL is refused, the supervisor "
    "detects it (robot_fault) and the run's speedStop is the zero within the bound",
    "twin/palpation/probe/frozen": "the frozen-stream check judges only while the TCP moves faster than "
    "safety.frozen_min_speed_mps; pressing in, the probe's held value is what it read (no consequence here)",
}


def _summary_lines(rows: list[dict[str, Any]], cfg: Config) -> list[str]:
    """Per bound of issue 8: the rows it applies to, how many meet it, the worst figure."""
    sc, fc = cfg.safety, cfg.faults
    out = ["## Which rows meet which bound", "",
           "| bound | rows it applies to | meet it | worst figure |", "|---|---|---|---|"]

    def add(name: str, rs: list[dict], ok: Callable[[dict], bool], worst: str) -> None:
        n_ok = sum(1 for r in rs if ok(r))
        bad = [r["case"] for r in rs if not ok(r)]
        out.append(f"| {name} | {len(rs)} | {n_ok}" + (f" (not: {', '.join('`' + b + '`' for b in bad)})" if bad
                                                      else "") + f" | {worst} |")

    lat = [r for r in rows if r.get("latched")]
    add(f"command zero within {sc.fault_stop_cycles} cycles of detection", lat,
        lambda r: r.get("cycles_to_zero") is not None and r["cycles_to_zero"] <= sc.fault_stop_cycles,
        f"{max((r['cycles_to_zero'] or 0) for r in lat) if lat else '—'} cycles")
    wd = [r for r in rows if r.get("world") == "twin" and r.get("target") == "wrist" and r["fault"] in _DROPOUT_KINDS]
    add(f"wrist dropout/stale/delay detected within {fc.matrix_max_detect_dropout_s * 1e3:g} ms (twin)", wd,
        lambda r: r.get("detect_ms") is not None and r["detect_ms"] <= fc.matrix_max_detect_dropout_s * 1e3 + 1e-9,
        f"{max((r['detect_ms'] or math.inf) for r in wd) if wd else '—'} ms")
    pd = [r for r in rows if r.get("world") == "twin" and r.get("target") == "probe" and r["fault"] in _DROPOUT_KINDS]
    pb = (sc.probe_stale_s + 1.0 / cfg.sensors.probe_rate_hz) * 1e3
    add(f"probe dropout/stale/delay detected within {pb:g} ms (probe_stale_s + one period; twin)", pd,
        lambda r: r.get("detect_ms") is not None and r["detect_ms"] <= pb + 1e-9,
        f"{max((r['detect_ms'] or math.inf) for r in pd) if pd else '—'} ms")
    add(f"probe dropout/stale/delay detected within the issue's {fc.matrix_max_detect_dropout_s * 1e3:g} ms of the "
        "onset (twin)",
        pd, lambda r: r.get("detect_ms") is not None and r["detect_ms"] <= fc.matrix_max_detect_dropout_s * 1e3 + 1e-9,
        f"{max((r['detect_ms'] or math.inf) for r in pd) if pd else '—'} ms")
    dd = wd + pd
    add(f"dropout/stale/delay detected within the issue's {fc.matrix_max_detect_dropout_s * 1e3:g} ms of the first "
        "sample that failed to come (twin, both sensors)", dd,
        lambda r: r.get("missed_to_detect_ms") is not None
        and r["missed_to_detect_ms"] <= fc.matrix_max_detect_dropout_s * 1e3 + 1e-9,
        f"{max(_or_inf(r.get('missed_to_detect_ms')) for r in dd) if dd else '—'} ms")
    at = [r for r in rows if r.get("fault") in _AT_ONCE_KINDS and r.get("target") in ("wrist", "probe")]
    add("NaN/inf/saturation detected at once (by the first cycle given the sample)", at,
        lambda r: r.get("detect_ms") is not None and (r.get("sample_to_detect_cycles") or 0) == 0,
        f"{max((r.get('sample_to_detect_cycles') or 0) for r in at) if at else '—'} cycles, "
        f"{max((r.get('sample_to_detect_ms') or 0.0) for r in at) if at else 0:.3f} ms after arrival")
    add(f"speed caps {sc.max_linear_speed_mps:g} m/s, {sc.max_angular_speed_rps:g} rad/s", rows,
        lambda r: r["max_cmd_mps"] <= sc.max_linear_speed_mps + 1e-9
        and r["max_cmd_rps"] <= sc.max_angular_speed_rps + 1e-9,
        f"{max(r['max_cmd_mps'] for r in rows) * 1e3:.1f} mm/s, {max(r['max_cmd_rps'] for r in rows):.3f} rad/s")
    add(f"acceleration caps {sc.max_linear_accel_mps2:g} m/s², {sc.max_angular_accel_rps2:g} rad/s² (healthy "
        "cycles; speed-up everywhere)", rows,
        lambda r: r["max_accel_mps2"] <= sc.max_linear_accel_mps2 * (1 + 1e-6) + 1e-9
        and r["max_ang_accel_rps2"] <= sc.max_angular_accel_rps2 * (1 + 1e-6) + 1e-9
        and r["max_speedup_mps2"] <= sc.max_linear_accel_mps2 * (1 + 1e-6) + 1e-9,
        f"{max(r['max_accel_mps2'] for r in rows):.3f} m/s², {max(r['max_ang_accel_rps2'] for r in rows):.3f} rad/s², "
        f"speed-up {max(r['max_speedup_mps2'] for r in rows):.3f} m/s²")
    fr = [r for r in rows if r.get("peak_force_n") is not None]
    fmax = sc.probe_force_limit_n * (1 + fc.matrix_force_margin)
    add(f"contact force below {fmax:.1f} N", fr, lambda r: r["peak_force_n"] <= fmax,
        f"{max(r['peak_force_n'] for r in fr) if fr else 0:.2f} N")
    add("log complete", rows, lambda r: bool(r.get("log_complete")), "—")
    return out


def _jump_lines(cfg: Config) -> list[str]:
    """What the sensor jump test can see, from the configuration (core.safety's rule, solved for the jump size)."""
    js, fr = cfg.safety, cfg.frames
    lever = np.subtract(fr.grip_point_tcp_m, fr.wrist_origin_tcp_m)
    floor = max(js.jump_step_n, js.jump_persist_n)
    out = ["## The sensor jump test: what it sees", "",
           "`core.safety` (WRIST_JUMP / PROBE_JUMP; module doc) on a bias jump of size Δ, from the keys "
           f"(`safety.jump_step_n` = {js.jump_step_n:g} N, `jump_probe_step_n` = {js.jump_probe_step_n:g} N, "
           f"`jump_persist_n` = {js.jump_persist_n:g} N, `jump_release_n` = {js.jump_release_n:g} N, "
           f"`jump_torque_nm` = {js.jump_torque_nm:g} N·m, `jump_grip_tol_m` = {js.jump_grip_tol_m:g} m, "
           f"`jump_window_s` = {js.jump_window_s * 1e3:g} ms) and the sensor-to-grip lever "
           f"{tuple(round(float(x), 3) for x in lever)} m (TCP frame):", "",
           f"- a probe jump is seen from Δ > {max(js.jump_probe_step_n, js.jump_persist_n):g} N in any direction "
           "(unless a larger hand step starts in the same window: then it is put on the wrist);",
           "- a force-only wrist jump must step the residual by more than "
           f"{js.jump_step_n:g} N in one sample and carry a torque mismatch |lever × Δ| above "
           f"{js.jump_torque_nm:g} N·m + {js.jump_grip_tol_m:g} m × Δ (a hand's force at the grip has that torque, "
           "a slipped zero has none); per TCP axis the smallest jump seen is:", ""]
    axes = (("x (across)", (1.0, 0.0, 0.0)), ("y (across)", (0.0, 1.0, 0.0)), ("z (the tool axis)", (0.0, 0.0, 1.0)))
    for name, d in axes:
        arm = float(np.linalg.norm(np.cross(lever, d)))
        if arm <= js.jump_grip_tol_m:
            txt = f"never (the lever's arm across it, {arm * 1e3:.0f} mm, is within the grip tolerance)"
        else:
            txt = f"{max(floor, js.jump_torque_nm / (arm - js.jump_grip_tol_m)):.1f} N (arm {arm * 1e3:.0f} mm)"
        out.append(f"  - {name}: {txt};")
    out += ["", "- every jump is declared one `jump_window_s` after its first sample and latched until a rebias; "
            "smaller jumps, and a jump that takes the hand residual to about zero (it looks like a release), are "
            "not seen: such an offset drives the robot as a hand force of that size would (the admittance law's "
            "deadband, speed and acceleration caps, the probe-force limit and the contact fixture still apply)."]
    return out


def _normal_lines(normal: list[dict[str, Any]], cfg: Config) -> list[str]:
    js = cfg.safety
    out = ["## Normal operation: no false alarms", "",
           "Every twin scenario with the default configuration and no fault (`run_normal_operation`, seed "
           f"{cfg.faults.matrix_seed}): the onsets of fault reasons must be zero. The sensor jump test's record: its "
           f"candidates (a residual step above {js.jump_step_n:g} N or a probe step above {js.jump_probe_step_n:g} N), "
           "the largest residual change it judged harmless, the hand steps only its torque test told from a jump "
           f"(residual moved > {js.jump_persist_n:g} N and stayed > {js.jump_release_n:g} N) with their torque change "
           f"and its fraction of the threshold ({js.jump_torque_nm:g} N·m + {js.jump_grip_tol_m:g} m × the change; 1 "
           "would be a false alarm), and the largest change of a probe-attributed candidate (fault above "
           f"{js.jump_persist_n:g} N).", "",
           "| scenario | s | faults | limits (onsets) | jump candidates | largest harmless change N | hand steps | "
           "their torque change N·m (fraction) | probe-attributed change N |", "|---|---|---|---|---|---|---|---|---|"]
    for r in normal:
        if "error" in r:
            out.append(f"| `{r['scenario']}` | — | **{r['error']}** | | | | | | |")
            continue
        fl = ", ".join(f"{k} {v}" for k, v in r["faults"].items()) or "none"
        li = ", ".join(f"{k} {v}" for k, v in r["limits"].items()) or "none"
        tq = "—" if r["jump_hand_step_max_torque_nm"] is None else \
            f"{r['jump_hand_step_max_torque_nm']:.3f} ({r['jump_hand_step_max_ratio']:.2f})"
        pc = "—" if r["jump_probe_max_change_n"] is None else f"{r['jump_probe_max_change_n']:.2f}"
        out.append(f"| `{r['scenario']}` | {r['seconds']:g} | {'**' + fl + '**' if r['faults'] else fl} | {li} | "
                   f"{r['jump_candidates']} | {r['jump_max_benign_change_n']:.2f} | {r['jump_hand_steps']} | {tq} | "
                   f"{pc} |")
    return out


def fuzz_summary(text: str, seconds: float | None = None, examples: int | None = None) -> dict[str, Any]:
    """The per-test counts of a pytest run with ``--hypothesis-show-statistics`` (the long fuzz mode)."""
    import re

    tests: list[dict[str, Any]] = []
    cur: dict[str, Any] | None = None
    for line in text.splitlines():
        m = re.match(r"^(tests/\S+::\S+?):\s*$", line.strip())
        if m:
            cur = {"test": m.group(1), "passing": 0, "failing": 0, "invalid": 0}
            tests.append(cur)
            continue
        m = re.search(r"- (\d+) passing, (\d+) failing, and (\d+) invalid", line)
        if m and cur is not None:
            cur["passing"] += int(m.group(1))
            cur["failing"] += int(m.group(2))
            cur["invalid"] += int(m.group(3))
    durations: dict[str, list[float]] = {}   # a test run twice (two runs in the text) has two, in order
    for m in re.finditer(r"^\s*([0-9.]+)s call\s+(\S+)", text, re.M):
        durations.setdefault(m.group(2), []).append(float(m.group(1)))
    for t in tests:
        d = durations.get(t["test"])
        t["seconds"] = d.pop(0) if d else None
    # one summary line per pytest run in the text ("=== 2 passed in 3.1s ===", or "-q"'s bare form)
    runs = re.findall(r"^(?:=+ )?(\d+ (?:passed|failed)[^\n]*?) in ([0-9.]+)s", text, re.M)
    return {"tests": tests, "result": "; ".join(r for r, _ in runs) or None,
            "seconds": seconds if seconds is not None else (sum(float(x) for _, x in runs) if runs else None),
            "examples_setting": examples}


_CODEC_OF = (("rtde", "RTDE"), ("dashboard", "dashboard"), ("rtu", "Robotiq RTU"), ("ascii", "Robotiq ASCII"),
             ("variense_layouts.py::test_layout_stream_of_frames_and_garbage_never_raises[public]", "Variense public"),
             ("variense_layouts.py::test_layout_stream_of_frames_and_garbage_never_raises[seed]", "Variense seed"),
             ("variense", "Variense (any layout)"), ("loadcell", "load cell lines"), ("config", "config loader"))


def _fuzz_lines(fz: dict[str, Any]) -> list[str]:
    out = ["## Fuzzing: the long mode", "",
           f"`POWERSTEER_FUZZ_EXAMPLES={fz.get('examples_setting')}` (hypothesis `max_examples` per test; CI runs the "
           "default 200), one process, `--hypothesis-show-statistics`; the counts below are hypothesis's own "
           "(passing examples; invalid ones were rejected by a filter or `assume` before reaching the reader). "
           f"Result: {fz.get('result')}; {fz.get('seconds') or 0:.0f} s in all.", "",
           "| codec | test | cases run (passing) | failing | invalid | s |", "|---|---|---|---|---|---|"]
    for t in fz.get("tests", []):
        codec = next((name for key, name in _CODEC_OF if key in t["test"]), "?")
        sec = "—" if t.get("seconds") is None else f"{t['seconds']:.0f}"
        out.append(f"| {codec} | `{t['test']}` | {t['passing']} | {t['failing']} | {t['invalid']} | {sec} |")
    if fz.get("note"):
        out += ["", str(fz["note"])]
    return out


def render_markdown(rows: list[dict[str, Any]], cfg: Config, *, command: str = "powersteer faults",
                    extra: str = "", normal: list[dict[str, Any]] | None = None,
                    fuzz: dict[str, Any] | None = None, grip: list[dict[str, Any]] | None = None) -> str:
    """``docs/reliability.md``: the bounds, the table, which rows meet which bound, normal operation, fuzzing."""
    sc, fc = cfg.safety, cfg.faults
    arm_rows = [r if "violations" in r else {**r, "violations": arm_acceptance(r, cfg)} for r in rows if "force_n" in r]
    rows = [r if "violations" in r else {**r, "violations": acceptance(r, cfg)} for r in rows if "force_n" not in r]
    fmax = sc.probe_force_limit_n * (1 + fc.matrix_force_margin)
    n_bad = sum(1 for r in rows if r["violations"])
    lines = [
        "# Reliability: the fault matrix",
        "",
        f"Generated by `{command}` (do not edit by hand; run it again). Every row is one run with one fault "
        "injected, read back from its MCAP log (`powersteer.analysis.fault_matrix`).",
        "",
        "## Bounds (issue 8)",
        "",
        f"- the command reaches exactly zero within `safety.fault_stop_cycles` = {sc.fault_stop_cycles} control "
        f"cycles of the detection ({cfg.control.rate_hz:g} Hz, {cfg.control.period_s * 1e3:g} ms a cycle);",
        f"- a dropout is detected within {fc.matrix_max_detect_dropout_s * 1e3:g} ms of the onset: the wrist "
        f"(`safety.wrist_stale_s` = {sc.wrist_stale_s * 1e3:g} ms after the last sample of the "
        f"{cfg.sensors.wrist_rate_hz:g} Hz sensor). The {cfg.sensors.probe_rate_hz:g} Hz probe goes stale "
        f"`safety.probe_stale_s` = {sc.probe_stale_s * 1e3:g} ms "
        f"({sc.probe_stale_s * cfg.sensors.probe_rate_hz:g} periods, literature.md §4.5's 2-3 periods) "
        "after its last sample, so it is detected between probe_stale_s - one period and probe_stale_s after the "
        f"onset: its bound from the onset is {(sc.probe_stale_s + 1 / cfg.sensors.probe_rate_hz) * 1e3:g} ms. "
        f"Counted from the moment the first sample failed to come (the last one's arrival + one period: before it no "
        f"reader can tell a dropout from the ordinary wait; `missed→det ms`), both sensors must be detected within "
        f"the issue's {fc.matrix_max_detect_dropout_s * 1e3:g} ms, and the summary shows both counts (from the onset, "
        f"a 50 Hz probe would need probe_stale_s <= {fc.matrix_max_detect_dropout_s * 1e3:g} ms = 1.5 periods, "
        "10 ms for all jitter, for every onset phase);",
        "- NaN/inf and saturated readings are detected *at once*: by the first control cycle that receives the sample "
        "(`sample→det cycles` = the cycles that were given the sample, or a newer one, before the detecting one = 0, "
        "from the sample seq each command records; "
        "`sample→det ms` is the time from its arrival stamp to that cycle, up to one period plus the loop's jitter);",
        f"- no command above the speed caps ({sc.max_linear_speed_mps:g} m/s, {sc.max_angular_speed_rps:g} rad/s) "
        f"or the acceleration caps ({sc.max_linear_accel_mps2:g} m/s², {sc.max_angular_accel_rps2:g} rad/s²) on "
        "healthy cycles; the fault-stop ramp may brake harder (by design, `core/safety.py`), and no cycle speeds "
        "up faster than the cap;",
        f"- the contact force stays below {fmax:.1f} N (`safety.probe_force_limit_n` = {sc.probe_force_limit_n:g} N "
        f"+ {100 * fc.matrix_force_margin:g} %);",
        "- the log is complete (footer written, one command per cycle, every delivered sample recorded).",
        "",
        f"Twin runs: the seed's start-up (rebias of {fc.matrix_bias_samples} samples, arm), then the scenario; the "
        f"fault starts {fc.matrix_onset_circles_s:g} s into `circles` (moving in air) or "
        f"{fc.matrix_onset_palpation_s:g} s into `palpation` (in contact, pressing in) and lasts the remaining "
        f"{fc.matrix_observe_s:g} s. Emulated runs: one `powersteer run` session against `powersteer emulate`'s "
        "bench (real drivers, real wire protocols on loopback and pseudo-terminals), the faults one after the "
        "other, each followed by a re-arm; stale thresholds widened for the shared test machine "
        f"({', '.join(EMULATED_OVERRIDES)}).",
        "",
        f"**{len(rows)} cases, {n_bad} with a violation.**",
        "",
        "| case | detected as | detect ms | missed→det ms | sample→det ms | sample→det cycles | cycles to 0 | zero ms "
        "| v onset mm/s "
        "| peak cmd mm/s | peak TCP mm/s | F onset N | peak F N | max cmd mm/s | max cmd rad/s | max accel m/s² "
        "| max ang accel rad/s² | log | bounds |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append("| " + " | ".join([
            f"`{r['case']}`", _f(r.get("detected_as")), _f(r.get("detect_ms")), _f(r.get("missed_to_detect_ms")),
            _f(r.get("sample_to_detect_ms"), 3),
            _f(r.get("sample_to_detect_cycles")),
            _f(r.get("cycles_to_zero")), _f(r.get("zero_ms")), _f(r.get("v_onset_mps"), 1, 1e3),
            _f(r.get("peak_cmd_mps"), 1, 1e3), _f(r.get("peak_tcp_mps"), 1, 1e3), _f(r.get("force_onset_n"), 2),
            _f(r.get("peak_force_n"), 2), _f(r.get("max_cmd_mps"), 1, 1e3), _f(r.get("max_cmd_rps"), 3),
            _f(r.get("max_accel_mps2"), 2), _f(r.get("max_ang_accel_rps2"), 2),
            _f(r.get("log_complete")), "ok" if not r["violations"] else "**" + "; ".join(r["violations"]) + "**",
        ]) + " |")
    lines += [""] + _summary_lines(rows, cfg)
    wire = [r for r in rows if r.get("world") == "emulated" and "bad_frames" in r]
    if wire:
        lines += ["", "### Emulated: the readers' counters per wire fault", "",
                  "| case | bad frames | bytes discarded | reconnects |", "|---|---|---|---|"]
        for r in wire:
            lines.append(f"| `{r['case']}` | {r['bad_frames']} | {r['bytes_discarded']} | {r['reconnects']} |")
    undetected = [r for r in rows if r.get("detected_as") is None and r.get("fault") not in ("garbage", "truncated")]
    if undetected:
        lines += ["", "## Not detected", "",
                  "These faults left every reading finite, fresh and in range and passed the sensor jump test; the "
                  "rows show what they did instead (the caps and the probe-force limit held):", ""]
        for r in undetected:
            why = _UNDETECTABLE.get(r["case"])
            lines.append(f"- `{r['case']}`: peak command {_f(r.get('peak_cmd_mps'), 1, 1e3)} mm/s, peak contact "
                         f"force {_f(r.get('peak_force_n'), 2)} N" + (f". Why: {why}." if why else "."))
    if arm_rows:
        lines += [""] + arm_lines(arm_rows, cfg)
    lines += [""] + _jump_lines(cfg)
    if grip:
        lines += [""] + grip_lines(grip)
    if normal:
        lines += [""] + _normal_lines(normal, cfg)
    if fuzz:
        lines += [""] + _fuzz_lines(fuzz)
    if extra:
        lines += ["", extra.rstrip()]
    return "\n".join(lines) + "\n"


def grip_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The stiff-grip section of ``docs/reliability.md``."""
    lines = ["## Stiff grips (issue 19)", "",
             "A tense hand on the 20 cm stroke (`stiff-grip`); the grip stabilizer (`core/grip.py`) must detect the "
             "oscillation within 300 ms of its onset, keep the speed below the cap after it, quench it below 2 N "
             f"peak-to-peak ({GRIP_BAND_HZ[0]:g}-{GRIP_BAND_HZ[1]:g} Hz of the true hand force) within 1 s, and "
             "let the stroke finish within 1 cm.", "",
             "| case | onset s | detected s | delay ms | max speed after mm/s | capped cycles after "
             "| ptp 1 s after N | stroke error mm | bounds |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append("| " + " | ".join([
            f"`{r['case']}`", _f(r["onset_s"], 3), _f(r["detect_s"], 3), _f(r["detect_delay_ms"], 0),
            _f(r["max_speed_after_mps"], 1, 1e3), str(r["capped_after"]), _f(r["ptp_after_1s_n"], 2),
            _f(r["stroke_error_mm"], 2), "ok" if not r["violations"] else "**" + "; ".join(r["violations"]) + "**",
        ]) + " |")
    return lines


def arm_lines(rows: list[dict[str, Any]], cfg: Config) -> list[str]:
    """The reliability page's section for the arm rows."""
    sc = cfg.safety
    lines = ["## Arming with a hand on the tool (issue 19)", "",
             f"The hand pulls with the given force (its spring stretched while the robot stands) and the operator "
             f"asks to arm every cycle for 1 s; then the hand lets go. A safe arm needs the hand force below "
             f"`safety.arm_hand_force_max_n` = {sc.arm_hand_force_max_n:g} N for `safety.arm_hands_off_s` = "
             f"{sc.arm_hands_off_s:g} s, and the admittance output ramps in over `safety.arm_ramp_s` = "
             f"{sc.arm_ramp_s:g} s. Bounds: refused or ramped; the peak command below the caps "
             f"({sc.max_linear_speed_mps:g} m/s, {sc.max_angular_speed_rps:g} rad/s); no capped cycle in the first "
             "100 ms after the arm.", "",
             "| case | hand force at the request N | refused | arm after s | peak cmd mm/s | peak cmd rad/s "
             "| capped cycles first 100 ms | capped cycles | bounds |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append("| " + " | ".join([
            f"`{r['case']}`", _f(r.get("hand_force_at_ask_n"), 1), _f(r.get("refused")), _f(r.get("arm_delay_s"), 2),
            _f(r.get("peak_cmd_mps"), 1, 1e3), _f(r.get("peak_cmd_rps"), 3), _f(r.get("capped_first_100ms")),
            _f(r.get("capped_cycles")),
            "ok" if not r["violations"] else "**" + "; ".join(r["violations"]) + "**"]) + " |")
    msgs = sorted({r["refusal"] for r in rows if r.get("refusal")})
    if msgs:
        lines += ["", "The refusal says: " + " / ".join(f"\"{m}\"" for m in msgs)]
    return lines
