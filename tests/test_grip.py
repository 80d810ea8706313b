"""The grip stabilizer (issue 19): the energy tank on the hand-robot port, its recovery, a stiff grip on the twin."""

from __future__ import annotations

import math

import numpy as np
import pytest

from powersteer.config import load_config
from powersteer.core.grip import GripParams, GripStabilizer
from powersteer.record import read_log
from powersteer.sim import run_sim

DT = 0.002
CAP = 0.25


def _drive(stab: GripStabilizer, seconds: float, force, velocity, t0: float = 0.0) -> list[tuple[float, float]]:
    """Feed force(t) (N, along x) and velocity(t) (m/s, along x); returns (t, scale) per cycle."""
    out = []
    for k in range(int(round(seconds / DT))):
        t = t0 + k * DT
        s = stab.update(t, DT, [force(t), 0.0, 0.0, 0.0, 0.0, 0.0], [velocity(t), 0.0, 0.0, 0.0, 0.0, 0.0],
                        (0.0, 0.0, 0.0))
        out.append((t, s))
    return out


def test_passive_guiding_never_trips() -> None:
    """The robot following the hand (v = alpha F, in phase, at guiding and at oscillation frequencies): P >= 0."""
    stab = GripStabilizer(GripParams(), CAP)
    alpha = 0.0125

    def force(t: float) -> float:
        return 20.0 * math.sin(2 * math.pi * 0.4 * t) + 5.0 * math.sin(2 * math.pi * 3.0 * t)

    rows = _drive(stab, 10.0, force, lambda t: alpha * force(t))
    assert stab.detections == 0
    assert all(s == 1.0 for _t, s in rows)
    assert stab.level_j == pytest.approx(GripParams().tank_j)


def test_active_port_is_detected_when_the_tank_empties() -> None:
    """A 3 Hz oscillation with the velocity 120 deg behind the force feeds the hand 0.25 * A * B W on average
    (A = 10 N, B = 0.1 m/s: 0.25 W): the 0.02 J tank empties in ~0.08 s plus the high-pass's settling."""
    cfg = GripParams()
    stab = GripStabilizer(cfg, CAP)
    w = 2 * math.pi * 3.0
    rows = _drive(stab, 1.0, lambda t: 10.0 * math.sin(w * t), lambda t: 0.1 * math.sin(w * t - 2 * math.pi / 3))
    first = next(t for t, s in rows if s < 1.0)
    assert 0.04 <= first <= 0.3
    assert stab.last_detection_t >= first
    # one step, then the tank is held full for settle_s; the oscillation goes on, so it steps again
    assert rows[int(round(first / DT))][1] == pytest.approx(cfg.gain_step)
    assert stab.detections >= 2
    assert stab.scale == pytest.approx(max(cfg.min_gain, cfg.gain_step ** stab.detections))
    steps = [t for (t, s), (_t0, s0) in zip(rows[1:], rows[:-1], strict=True) if s < s0]
    assert min(np.diff(steps)) >= cfg.settle_s - 1e-9


def test_normal_feel_returns_after_the_hand_relaxes() -> None:
    cfg = GripParams()
    stab = GripStabilizer(cfg, CAP)
    w = 2 * math.pi * 3.0
    _drive(stab, 0.2, lambda t: 10.0 * math.sin(w * t), lambda t: 0.1 * math.sin(w * t - 2 * math.pi / 3))
    s0 = stab.scale
    assert s0 < 1.0
    # a tense hand (20 N, still robot): the lowered gain stays
    _drive(stab, 2.0, lambda t: 20.0, lambda t: 0.0, t0=0.2)
    assert stab.scale == s0
    # relaxed: after relax_s the scale climbs at return_rate_per_s
    _drive(stab, cfg.relax_s + 0.5, lambda t: 0.5, lambda t: 0.0, t0=2.2)
    assert stab.scale == pytest.approx(min(1.0, s0 + cfg.return_rate_per_s * 0.5), abs=2 * cfg.return_rate_per_s * DT)
    _drive(stab, 1.0 / cfg.return_rate_per_s, lambda t: 0.5, lambda t: 0.0, t0=3.7 + cfg.relax_s)
    assert stab.scale == 1.0 and not stab.active


def test_shape_scales_and_bounds_the_speed() -> None:
    cfg = GripParams()
    stab = GripStabilizer(cfg, CAP)
    twist = [0.3, 0.4, 0.0, 0.1, 0.0, 0.0]
    assert stab.shape(twist) is twist  # the normal feel: untouched
    stab.scale = 0.5
    out = stab.shape(twist)
    vmax = cfg.active_speed_fraction * CAP
    assert math.hypot(out[0], out[1]) == pytest.approx(min(0.25, vmax))
    assert out[0] / out[1] == pytest.approx(0.75)
    assert out[3] == pytest.approx(0.05)


def test_disabled_does_nothing() -> None:
    stab = GripStabilizer(GripParams(enabled=False), CAP)
    w = 2 * math.pi * 3.0
    _drive(stab, 1.0, lambda t: 10.0 * math.sin(w * t), lambda t: 0.1 * math.sin(w * t - 2 * math.pi / 3))
    assert stab.scale == 1.0 and stab.detections == 0


@pytest.fixture(scope="module")
def stiff_9000(tmp_path_factory):  # noqa: ANN001, ANN201
    cfg = load_config(overrides=["twin.scenario.stiff_grip_stiffness_n_per_m=9000"])
    out = tmp_path_factory.mktemp("grip9000")
    summary = run_sim(cfg, "stiff-grip", seed=0, out_dir=out, plots=False, snapshot=False)
    return cfg, summary, read_log(out / "log.mcap")


def test_stiff_grip_9000_is_caught_and_recovers(stiff_9000) -> None:  # noqa: ANN001
    """The 9000 N/m grip that fell into a ±250 mm/s limit cycle: detected, never at the cap after, decayed,
    the stroke completes; the summary counts the episode as a safety event."""
    cfg, summary, log = stiff_9000
    cmd, truth = log["/control/command"], log["/truth"]
    osc = np.array(["oscillation" in r for r in cmd["reasons"]])
    assert osc.any()
    i_det = int(np.flatnonzero(osc)[0])
    speed = np.linalg.norm(cmd["twist"][:, :3], axis=1)
    assert speed[i_det:].max() < cfg.safety.max_linear_speed_mps
    assert not any("speed_cap" in r for r in cmd["reasons"][i_det:])
    armed = np.flatnonzero(["not_armed" not in r for r in cmd["reasons"]])[0]
    x = truth["tcp_pose"][:, 0]
    assert abs((x[-1] - x[armed]) - cfg.twin.scenario.stroke_length_m) < 0.01
    f = np.linalg.norm(truth["hand_wrench_base"][:, :3], axis=1)
    last = truth.t >= truth.t[-1] - 1.0
    assert np.ptp(f[last]) < 2.0
    assert summary["metrics"]["safety_events"].get("oscillation", 0) >= 1


def test_fault_matrix_grip_row(stiff_9000) -> None:  # noqa: ANN001
    """The fault matrix's stiff-grip row, from the same run: its figures meet issue 19's bounds and render."""
    from powersteer.analysis.fault_grip import grip_acceptance, grip_figures
    from powersteer.analysis.fault_report import grip_lines

    cfg, _summary, log = stiff_9000
    row = grip_figures(log, cfg.twin.scenario.stroke_length_m, cfg.safety.max_linear_speed_mps)
    assert row["onset_s"] is not None and row["detect_s"] is not None
    assert 0.0 <= row["detect_delay_ms"] <= 300.0
    assert row["capped_after"] == 0 and not row["reached_cap_after"]
    assert row["ptp_after_1s_n"] < 2.0 and row["stroke_error_mm"] < 10.0
    assert grip_acceptance(row) == []
    text = "\n".join(grip_lines([{"case": "stiff-grip 9000 N/m", **row, "violations": []}]))
    assert "| `stiff-grip 9000 N/m` |" in text and "| ok |" in text
    # a row that breaks the bounds names each broken bound
    bad = {**row, "detect_delay_ms": 450.0, "reached_cap_after": True, "ptp_after_1s_n": 5.0, "stroke_error_mm": 20.0}
    assert len(grip_acceptance(bad)) == 4


def test_grip_figures_tell_the_hands_release_from_an_oscillation(stiff_9000) -> None:  # noqa: ANN001
    """The decay figure judges the oscillation, not the stroke's end: the same run's true hand force with an 80 N
    step (a stiff hand letting go at the stroke's end) added stays within the bound, while a 3 N, 4 Hz ripple that
    goes on after the release (an oscillation the stabilizer failed to end) breaks it."""
    from powersteer.analysis.fault_grip import GRIP_RELEASE_SETTLE_S, grip_acceptance, grip_figures
    from powersteer.record import TOPIC_TRUTH, Log, Table

    cfg, _summary, log = stiff_9000
    base = grip_figures(log, cfg.twin.scenario.stroke_length_m, cfg.safety.max_linear_speed_mps)
    tr = log[TOPIC_TRUTH]
    t_arm = base["detect_s"]
    assert t_arm is not None

    def with_force(fx):  # noqa: ANN001, ANN202
        cols = dict(tr.columns)
        w = np.array(cols["hand_wrench_base"], float)
        w[:, 0] = fx
        cols["hand_wrench_base"] = w
        out = Log({**log, TOPIC_TRUTH: Table(TOPIC_TRUTH, cols)})
        return grip_figures(out, cfg.twin.scenario.stroke_length_m, cfg.safety.max_linear_speed_mps)

    t = tr.t - tr.t[0]
    t_end = t[-1]
    t_step = t_end - 1.2                             # the release, 1.2 s before the end
    plateau = np.where(t < t_step, 80.0, 0.5)        # a saturated hand, then let go
    f_step = plateau + 0.05 * np.sin(2 * np.pi * 3.0 * t)
    step = with_force(f_step)
    assert step["release_s"] is not None
    assert step["ptp_after_1s_n"] < 2.0, step        # the 80 N step is no oscillation
    ripple = with_force(f_step + np.where(t > t_step + GRIP_RELEASE_SETTLE_S, 1.5 * np.sin(2 * np.pi * 4.0 * t), 0.0))
    assert ripple["ptp_after_1s_n"] > 2.5, ripple    # the ripple after the release is caught
    assert any("peak-to-peak" in v for v in grip_acceptance(ripple))
