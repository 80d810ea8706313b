"""A safe arm (issue 19): no arming while a hand pulls on the tool, and a soft start (twin)."""

from __future__ import annotations

import pytest

from powersteer.analysis.fault_arm import arm_acceptance, run_arm_case
from powersteer.config import load_config
from powersteer.session import build_controller

CFG = load_config()


@pytest.fixture(scope="module", params=[10.0, 30.0], ids=["10N", "30N"])
def arm_row(request, tmp_path_factory):  # noqa: ANN001, ANN201
    return run_arm_case(CFG, request.param, tmp_path_factory.mktemp(f"arm{request.param:g}"))


def test_arming_with_a_hand_pulling_is_refused_and_then_nothing_reaches_a_cap(arm_row):
    sc = CFG.safety
    assert arm_row["hand_force_at_ask_n"] == pytest.approx(arm_row["force_n"], rel=0.1)
    assert arm_row["refused"] and not arm_row["armed_while_pulling"]
    msg = arm_row["refusal"]
    assert "safety.arm_hand_force_max_n" in msg and "let go" in msg and f"{arm_row['force_n']:.0f}" in msg
    # it armed once the hand had let go for arm_hands_off_s, within the row's second of waiting
    assert arm_row["arm_delay_s"] is not None and arm_row["arm_delay_s"] >= 1.0 + sc.arm_hands_off_s - 0.05
    assert arm_row["peak_cmd_mps"] < sc.max_linear_speed_mps and arm_row["peak_cmd_rps"] < sc.max_angular_speed_rps
    assert arm_row["peak_cmd_mps"] > 0.01   # the hand guided it after the arm
    assert arm_row["capped_first_100ms"] == 0 and arm_row["capped_cycles"] == 0
    assert arm_acceptance(arm_row, CFG) == []


def test_without_the_gate_and_the_soft_start_a_30_N_pull_lurches_to_the_cap(tmp_path):
    cfg = load_config(None, ["safety.arm_hand_force_max_n=1e9", "safety.arm_hands_off_s=0", "safety.arm_ramp_s=0",
                             "grip.enabled=false"])   # the lurch alone: the grip stabilizer would slow it
    row = run_arm_case(cfg, 30.0, tmp_path, pull_s=0.3, after_s=0.0)
    assert row["armed_while_pulling"] and row["arm_delay_s"] == 0.0
    assert row["peak_cmd_mps"] == pytest.approx(cfg.safety.max_linear_speed_mps)
    assert row["capped_first_100ms"] > 20
    bad = arm_acceptance(row, cfg)
    assert any("speed cap" in b for b in bad) and any("first 100 ms" in b for b in bad)


def test_soft_start_gain_ramps_linearly_from_the_first_armed_cycle():
    _, ctl = build_controller(CFG)
    ramp = CFG.safety.arm_ramp_s
    assert ramp > 0
    ctl.arm()
    assert ctl.soft_start(5.0) == 0.0
    assert ctl.soft_start(5.0 + 0.5 * ramp) == pytest.approx(0.5)
    assert ctl.soft_start(5.0 + ramp + 1e-9) == 1.0 and ctl.soft_start(100.0) == 1.0
    ctl.disarm()
    ctl.arm()                                  # a re-arm starts a new ramp
    assert ctl.soft_start(200.0) == 0.0
    _, off = build_controller(load_config(None, ["safety.arm_ramp_s=0"]))
    off.arm()
    assert off.soft_start(0.0) == 1.0
