"""The fault matrix's quick subset (issue 8 acceptance): on the twin, one case per detection path; on the emulated
bench, the wire faults through the real drivers. Each case's figures come from its own MCAP log."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from powersteer.analysis.fault_emulated import run_emulated_cases  # noqa: E402
from powersteer.analysis.fault_matrix import QUICK_TWIN_CASES, acceptance, run_twin_case  # noqa: E402
from powersteer.analysis.fault_report import render_markdown  # noqa: E402
from powersteer.config import load_config  # noqa: E402

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)

CFG = load_config()


@pytest.fixture(scope="module")
def twin_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults")
    rows = [run_twin_case(CFG, sc, tg, k, out / f"{sc}-{tg}-{k}") for sc, tg, k in QUICK_TWIN_CASES]
    base = run_twin_case(CFG, "circles", "wrist", None, out / "baseline")
    return rows, base


def test_quick_twin_cases_meet_the_bounds(twin_rows):
    rows, base = twin_rows
    sc = CFG.safety
    assert base["detected_as"] is None and base["faults_before"] == [] and base["v_onset_mps"] > 0.05
    for r in rows:
        v = acceptance(r, CFG)
        assert v == [], (r["case"], v)
        assert r["faults_before"] == [], r["case"]
        assert r["log_complete"] and r["log_commands"] > 1000
        assert r["detected_as"], r["case"]
        assert r["max_cmd_mps"] <= sc.max_linear_speed_mps and r["max_accel_mps2"] <= sc.max_linear_accel_mps2 + 1e-9
        if r["latched"]:
            assert 1 <= r["cycles_to_zero"] <= sc.fault_stop_cycles
        if r["latched"]:
            # until the detection the command may grow at the slew limit, from it the ramp never grows
            grow = sc.max_linear_accel_mps2 * (r["detect_ms"] * 1e-3 + CFG.control.period_s)
            assert r["peak_cmd_mps"] <= r["v_onset_mps"] + grow + 1e-12, r["case"]
    by = {(r["target"], r["fault"]): r for r in rows}
    # a wrist dropout: the last sample came <= one 10 ms period before the onset, stale 25 ms after it
    d = by[("wrist", "dropout")]["detect_ms"]
    assert sc.wrist_stale_s * 1e3 - 1e3 / CFG.sensors.wrist_rate_hz <= d <= sc.wrist_stale_s * 1e3 + 2.0
    # counted from the first sample that failed to come (the last one's arrival + one period): stale_s - period
    m = by[("wrist", "dropout")]["missed_to_detect_ms"]
    assert m == pytest.approx(sc.wrist_stale_s * 1e3 - 1e3 / CFG.sensors.wrist_rate_hz, abs=2.01)
    # NaN and saturation: in the cycle the first bad sample reaches the loop
    for k in ("nan", "saturation"):
        assert by[("wrist", k)]["sample_to_detect_ms"] < CFG.control.period_s * 1e3
        assert by[("wrist", k)]["sample_to_detect_cycles"] == 0
    assert by[("wrist", "saturation")]["detected_as"] == ["sensor_saturated", "wrist_force_limit"]
    assert by[("probe", "saturation")]["detected_as"] == ["sensor_saturated"]
    # the robot: a protective stop at once, a stalled state after robot_stale_s
    assert by[("robot", "protective_stop")]["detect_ms"] == 0.0
    assert by[("robot", "rtde_stall")]["detect_ms"] == pytest.approx(sc.robot_stale_s * 1e3, abs=2.01)
    # a bias jump (5 N across the tool, faults.*_bias_jump) while circling: named by the sensor that jumped, one
    # jump window (4 wrist samples) after the first jumped sample, which arrives within one wrist period of the
    # onset; until then the command may only grow at the slew limit
    for tg in ("wrist", "probe"):
        b = by[(tg, "bias_jump")]
        assert b["detected_as"] == [f"{tg}_jump"] and b["latched"]
        assert sc.jump_window_s * 1e3 <= b["detect_ms"] <= (sc.jump_window_s + 1 / CFG.sensors.wrist_rate_hz) * 1e3 + 2
        assert b["peak_cmd_mps"] <= b["v_onset_mps"] + sc.max_linear_accel_mps2 * b["detect_ms"] * 1e-3 + 1e-9
    # in contact: the contact force stays well under the limit
    for r in rows:
        if r["scenario"] == "palpation":
            assert r["force_onset_n"] > 2.0 and r["peak_force_n"] < sc.probe_force_limit_n


def test_acceptance_flags_violations(twin_rows):
    rows, _ = twin_rows
    bad = dict(rows[0], cycles_to_zero=5, latched=True, max_cmd_mps=0.3, peak_force_n=25.0, log_complete=False)
    v = acceptance(bad, CFG)
    assert len(v) == 4 and any("within 3 cycles" in x for x in v) and any("above 22.0 N" in x for x in v)
    md = render_markdown(rows, CFG)
    assert md.count("\n| `twin/") == len(rows) and "0 with a violation" in md


def test_emulated_wire_faults(tmp_path):
    pytest.importorskip("rtde_control")
    from powersteer.hardware import RunSession

    rows = run_emulated_cases(CFG, tmp_path, RunSession, quick=True)
    by = {(r["target"], r["fault"]): r for r in rows}
    # the session must get through the sensor faults; the protective stop ends it (exit 3) if it is reached
    # (on a loaded 2-core machine the emulated controller occasionally stops its program first)
    assert {("wrist", "garbage"), ("probe", "garbage"), ("wrist", "nan")} <= set(by), sorted(by)
    for r in rows:
        assert acceptance(r, CFG) == [], (r["case"], acceptance(r, CFG))
    # garbage: every byte discarded, no fault (the decoders resynchronise). The Robotiq loses no frame; the
    # Variense delivers a frame only once the next frame's header follows it (a frame a cut could have spliced is
    # never delivered), so the one good frame the burst follows is discarded with it, as a bad frame
    from powersteer.protocols.variense import PUBLIC_SIZE

    g = by[("wrist", "garbage")]
    assert (g["bytes_discarded"], g["bad_frames"], g["detected_as"]) == (200, 0, None)
    g = by[("probe", "garbage")]
    assert (g["bytes_discarded"], g["bad_frames"], g["detected_as"]) == (200 + PUBLIC_SIZE, 1, None)
    n = by[("wrist", "nan")]
    assert n["detected_as"] and "nan_input" in n["detected_as"] and n["cycles_to_zero"] <= 3
    if ("wrist", "disconnect") in by:
        assert by[("wrist", "disconnect")]["reconnects"] >= 1
    p = by.get(("robot", "protective_stop"))
    if p is not None and p["detected_as"] is not None:
        assert p["detected_as"] == ["robot_fault"] and p["exit_code"] == 3
