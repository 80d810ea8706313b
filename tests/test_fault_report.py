"""The fault matrix's report (``powersteer faults``): the long-fuzz statistics parser and the per-bound summary,
on known inputs."""

from __future__ import annotations

from pathlib import Path

from powersteer.analysis.fault_matrix import acceptance
from powersteer.analysis.fault_report import fuzz_summary, render_markdown
from powersteer.config import load_config

CFG = load_config()

PYTEST_OUT = """\
tests/test_protocols_rtde.py::test_arbitrary_bytes_never_raise_and_every_byte_is_accounted:

  - during generate phase (210.11 seconds):
    - Typical runtimes: ~ 1-2 ms, of which ~ 0-1 ms in data generation
    - 100000 passing, 0 failing, and 11538 invalid test cases

  - Stopped because settings.max_examples=100000

tests/test_fuzz_variense_layouts.py::test_layout_stream_of_frames_and_garbage_never_raises[seed]:

  - during reuse phase (0.01 seconds):
    - 1 passing, 0 failing, and 0 invalid test cases
  - during generate phase (200.5 seconds):
    - 99999 passing, 0 failing, and 12 invalid test cases

============================= slowest durations =============================
211.20s call     tests/test_protocols_rtde.py::test_arbitrary_bytes_never_raise_and_every_byte_is_accounted
201.00s call     tests/test_fuzz_variense_layouts.py::test_layout_stream_of_frames_and_garbage_never_raises[seed]
======================= 2 passed in 412.34s (0:06:52) ========================
"""


def test_fuzz_summary_counts_every_phase():
    fz = fuzz_summary(PYTEST_OUT, examples=100000)
    assert [t["test"].split("::")[0] for t in fz["tests"]] == ["tests/test_protocols_rtde.py",
                                                              "tests/test_fuzz_variense_layouts.py"]
    rtde, seed = fz["tests"]
    assert (rtde["passing"], rtde["failing"], rtde["invalid"], rtde["seconds"]) == (100000, 0, 11538, 211.2)
    assert (seed["passing"], seed["invalid"], seed["seconds"]) == (100000, 12, 201.0)   # reuse + generate
    assert fz["result"] == "2 passed" and fz["seconds"] == 412.34 and fz["examples_setting"] == 100000


def _row(**kw):
    base = {"case": "twin/circles/wrist/nan", "world": "twin", "scenario": "circles", "target": "wrist",
            "fault": "nan", "detected_as": ["nan_input"], "detect_ms": 4.0, "sample_to_detect_ms": 0.0,
            "sample_to_detect_cycles": 0, "latched": True, "cycles_to_zero": 3, "zero_ms": 8.0, "v_onset_mps": 0.12,
            "peak_cmd_mps": 0.12, "peak_tcp_mps": 0.12, "force_onset_n": 0.0, "peak_force_n": 0.0,
            "max_cmd_mps": 0.13, "max_cmd_rps": 0.1, "max_accel_mps2": 2.5, "max_ang_accel_rps2": 1.0,
            "max_speedup_mps2": 2.5, "log_complete": True}
    base.update(kw)
    return base


def test_at_once_means_zero_cycles_and_the_summary_names_the_rows():
    ok = _row()
    late = _row(case="emulated/circles/wrist/nan", world="emulated", sample_to_detect_ms=2.3,
                sample_to_detect_cycles=1)
    assert acceptance(ok, CFG) == []
    v = acceptance(late, CFG)
    assert len(v) == 1 and "1 cycle(s) received the first bad sample" in v[0] and "2.3 ms" in v[0]
    # 2.3 ms after the arrival stamp but by the first cycle that got the sample: at once
    jitter = _row(case="emulated/circles/wrist/nan2", world="emulated", sample_to_detect_ms=2.3)
    assert acceptance(jitter, CFG) == []
    md = render_markdown([ok, late, jitter], CFG)
    line = next(x for x in md.splitlines() if x.startswith("| NaN/inf/saturation detected at once"))
    assert "| 3 | 2 (not: `emulated/circles/wrist/nan`) | 1 cycles, 2.300 ms after arrival |" in line
    assert "**3 cases, 1 with a violation.**" in md
    cyc = next(x for x in md.splitlines() if x.startswith("| command zero within 3 cycles"))
    assert "| 3 | 3 | 3 cycles |" in cyc


def test_normal_operation_counts_fault_onsets():
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from powersteer.analysis.fault_matrix import run_normal_operation

    # palpation's hand steps its push (> jump_persist_n, the hand stays on): only the torque test tells it from a
    # jump. With no torque allowance at all it is flagged, with the defaults it is not
    strict = load_config(None, ["safety.jump_grip_tol_m=0", "safety.jump_torque_nm=1e-6"])
    (row,) = run_normal_operation(strict, ["palpation"])
    assert row["faults"].get("wrist_jump") == 1 and row["faults"].get("fault_stop") == 1
    (row,) = run_normal_operation(load_config(), ["palpation"])
    assert row["faults"] == {} and row["jump_hand_steps"] >= 1 and 0.0 < row["jump_hand_step_max_ratio"] < 1.0


def _faults_cli(monkeypatch, tmp_path, *argv):
    """``powersteer faults`` with the matrix replaced by one known row (the routing of the table is under test,
    not the cases: those run in test_faults_matrix.py), in a checkout-like working directory whose committed
    ``docs/reliability.md`` must stay as it is."""
    import powersteer.analysis.fault_grip as fg
    import powersteer.analysis.fault_matrix as fm
    from powersteer.cli import main

    row = _row()
    row["violations"] = acceptance(row, CFG)
    seen = {}

    def fake_matrix(cfg, out_dir, *, quick=False, progress=None, run_emulated=None, **_rows):
        seen["out_dir"], seen["quick"] = out_dir, quick
        return [dict(row)]

    monkeypatch.setattr(fm, "run_matrix", fake_matrix)
    monkeypatch.setattr(fg, "run_grip_cases", lambda cfg, runs, progress=None: [])   # the stiff grips' own tests
    monkeypatch.chdir(tmp_path)
    docs = tmp_path / "docs" / "reliability.md"
    docs.parent.mkdir(exist_ok=True)
    if not docs.exists():
        docs.write_text("the committed full report (53 cases)\n", encoding="utf-8")
    code = main(["faults", *argv])
    return code, seen, docs


def test_quick_faults_write_next_to_their_runs_not_into_docs(monkeypatch, tmp_path, capsys):
    """Issue 18 item 4: ``powersteer faults --quick`` never overwrites the committed report; its table goes next to
    the cases' logs (``--runs``), or to a kept temporary folder whose path it prints, or to ``--out``."""
    code, seen, docs = _faults_cli(monkeypatch, tmp_path, "--quick", "--runs", "rq")
    assert code == 0 and seen["quick"] and str(seen["out_dir"]) == "rq"
    assert docs.read_text(encoding="utf-8") == "the committed full report (53 cases)\n"
    table = (tmp_path / "rq" / "reliability.md").read_text(encoding="utf-8")
    assert "Generated by `powersteer faults --quick`" in table and "**1 cases, 0 with a violation.**" in table
    assert "wrote rq/reliability.md" in capsys.readouterr().err

    # no --runs: a new temporary folder, kept, named on stderr; nothing written in the working directory
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    code, seen, docs = _faults_cli(monkeypatch, tmp_path, "--quick")
    assert code == 0 and docs.read_text(encoding="utf-8") == "the committed full report (53 cases)\n"
    runs = Path(seen["out_dir"])
    assert runs.parent == tmp_path / "tmp" and runs.name.startswith("powersteer-faults-")
    assert (runs / "reliability.md").is_file()
    assert f"wrote {runs / 'reliability.md'}" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["docs", "rq", "tmp"]

    # asked for: the committed report is written (and its command line says how)
    code, seen, docs = _faults_cli(monkeypatch, tmp_path, "--runs", "rf", "--no-normal", "--out",
                                   "docs/reliability.md")
    assert code == 0
    text = docs.read_text(encoding="utf-8")
    assert "Generated by `powersteer faults --no-normal --out docs/reliability.md`" in text
    assert not (tmp_path / "rf" / "reliability.md").exists()
