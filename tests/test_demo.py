"""``powersteer demo`` (what ``make demo`` runs): the tour on the twin, its whole-run and per-segment figures."""

from __future__ import annotations

import json

from powersteer.cli import main
from powersteer.config import Config


def test_demo_prints_each_segment_against_the_bench_targets(tmp_path, capsys):
    demo = tmp_path / "tour"
    assert main(["demo", "--no-plots", "--out", str(demo)]) == 0
    text = capsys.readouterr().out
    s = json.loads((demo / "summary.json").read_text())
    ev = Config().evaluation
    segs = {r["segment"]: r for r in s["segments"]}
    assert list(segs) == ["static", "circles", "stroke", "release", "return", "scan"]
    # the default configuration meets the targets that the tour's segments are about
    assert segs["static"]["noise_reduction"] >= ev.target_noise_reduction
    assert abs(segs["circles"]["phase_lag_ms"]) <= ev.target_phase_lag_ms
    assert segs["scan"]["lift_off_events"] == 0
    assert all(tg["met"] for r in s["segments"] for tg in r.get("targets", {}).values())
    # the held contact of the scan: ~10 N, steady
    assert 9.0 < segs["scan"]["contact_force_mean_n"] < 11.5 and segs["scan"]["contact_force_std_n"] < 0.15
    # the release: coasting from ~0.1 m/s, no longer than the acceleration cap's own braking distance
    # v^2 / (2 a) plus 35 ms at the release speed (sensor latency, filter, speedl dead time)
    a = Config().safety.max_linear_accel_mps2
    v = segs["release"]["release_speed_mps"]
    assert 0.07 < v < 0.13
    assert segs["release"]["coast_distance_mm"] <= (v * v / (2 * a) + 0.035 * v) * 1e3
    # let go, the robot holds its pose: after the release's coast and after the scan's lift
    assert segs["release"]["hands_off_drift_mm"] < 0.05 and segs["scan"]["hands_off_drift_mm"] < 0.05
    assert s["metrics"]["hands_off_drift_mm"] < 0.05
    # the shaping limits are counted in cycles per segment, not as safety events; no fault in the tour
    assert set(s["metrics"]["safety_events"]) <= {"probe_force_limit", "workspace"}
    assert sum(sum(r["limiter_cycles"].values()) for r in s["segments"]) <= sum(
        s["metrics"]["limiter_cycles"].values())
    # what the operator reads: one line per figure, the target next to it
    assert "per segment" in text
    for figure in ("noise_reduction", "phase_lag_ms", "lift_off_events"):
        assert any(figure in r and r.endswith(": met") for r in text.splitlines()), figure
    assert "MISSED" not in text
