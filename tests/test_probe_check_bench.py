"""The load cell's press check on the emulated bench (issue 18 item 5): ``powersteer check probe --robot`` and
``powersteer run``'s start-up step, with the twin's default cell (saturated as the seed's: compression moves its
output by less than one ADC bit, twin.loadcell) and with a healthy one. The robot presses the probe onto the
palpation phantom (10 cm below home) until the Robotiq feels run.probe_press_force_n, holds, and returns home.

The descent runs at 2 cm/s here instead of the default 1 cm/s (half the wall time; the stop adds ~0.4 mm, ~1 N on
the 3000 N/m phantom), and the robot's watchdog allows 0.5 s instead of 0.1 s (devices.ur_watchdog_min_hz): on a
loaded shared host a 0.1 s scheduling gap of the client or of the emulator's RTDE thread stops the control script,
which is what the watchdog is for, not what is tested here."""

from __future__ import annotations

import json

import numpy as np
import pytest

from powersteer.cli import main
from powersteer.hardware import EXIT_STARTUP
from test_run_helpers import bench, make_config, session

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)

FAST = "run.probe_press_speed_mps=0.02"
LOADED = "devices.ur_watchdog_min_hz=2"


def _home_error_m(emu, cfg) -> float:
    pose = np.asarray(emu.call("robot_state")["tcp_pose"], dtype=float)
    return float(np.linalg.norm(pose[:3] - np.asarray(cfg.robot.home_tcp_pose[:3])))


def _check(emu, capsys, *sets: str) -> tuple[int, dict, str]:
    ep = emu.endpoints()
    argv = ["check", "probe", "--robot", ep["robot"], "--wrist", ep["wrist"], "--probe", ep["probe"], "--yes",
            "--json"]
    for s in sets:
        argv += ["--set", s]
    code = main(argv)
    out = capsys.readouterr()
    print(out.err)
    return code, json.loads(out.out.strip().splitlines()[-1]), out.err


@pytest.mark.parametrize("mode", ["saturated", "healthy"])
def test_check_probe_presses_the_phantom_and_judges_the_cell(mode, capsys):
    sets = (FAST, LOADED, f"twin.loadcell.mode={mode}")
    cfg = make_config(*sets)
    with bench(cfg, "palpation", 0, probe="loadcell") as emu:
        code, v, err = _check(emu, capsys, *sets)
        back = _home_error_m(emu, cfg)
        truth = emu.call("truth")
    print(f"\n{mode}: exit {code}: {v['status']}: {v['reason']}\n  press {v['press_n']:.2f} N, counts "
          f"{v['observed_delta_counts']:+.0f} of {v['expected_delta_counts']:+.0f}, back at home within "
          f"{back * 1e3:.2f} mm")
    assert "pressed after" in err and "back to the start pose" in err, err
    # the wrist felt the press (compression along the cell's axis reads negative); the stop's overshoot is ~1 N
    # (0.4 mm at 2 cm/s) on an idle host, a 0.1 s scheduling gap on a loaded one adds 2 mm (6 N)
    assert -20.0 < v["press_n"] <= -cfg.run.probe_press_force_n
    assert v["expected_delta_counts"] == pytest.approx(v["press_n"] / cfg.devices.loadcell_gain_n_per_count)
    assert back < 1e-3 and float(np.linalg.norm(truth["probe_contact_force_base"])) == 0.0   # off the phantom
    if mode == "saturated":
        assert code == 4 and v["status"] == "stuck" and v["usable"] is False
        assert "stuck" in v["reason"] and abs(v["observed_delta_counts"]) <= cfg.devices.loadcell_stuck_max_counts
        assert "STUCK: loadcell unusable: stuck" in err
    else:
        assert code == 0 and v["status"] == "ok" and v["usable"] is True, v["reason"]
        ratio = v["observed_delta_counts"] / v["expected_delta_counts"]
        assert 0.9 < ratio < 1.1, ratio   # the twin's cell and the Robotiq see the same contact force


def test_run_refuses_to_arm_with_the_saturated_cell(tmp_path):
    """run.probe_check = refuse (the default): the start-up press finds the cell stuck, the run ends with exit 1
    before the rebias, nothing armed, the robot back at home; with 'warn' it says so and arms."""
    cfg = make_config(FAST, LOADED)
    assert cfg.run.probe_check == "refuse" and cfg.twin.loadcell.mode == "saturated"
    with bench(cfg, "palpation", 0, probe="loadcell") as emu:
        s = session(cfg, emu, tmp_path / "refuse", seconds=1.0)
        code = s.run()
        back = _home_error_m(emu, cfg)
    print("\n" + "\n".join(s.messages))
    assert code == EXIT_STARTUP and s.t_armed is None, s.messages
    msg = s.exit_reason
    assert msg.startswith("probe check: loadcell unusable: stuck") and "does not arm" in msg, msg
    assert "run.probe_check=warn" in msg
    assert not any(m.startswith("rebias") for m in s.messages)   # refused before the rebias
    assert back < 1e-3

    cfg = make_config(FAST, LOADED, "run.probe_check=warn")
    with bench(cfg, "palpation", 0, probe="loadcell") as emu:
        s = session(cfg, emu, tmp_path / "warn", seconds=1.0)
        code = s.run()
    assert code == 0 and s.t_armed is not None, s.messages
    warn = [m for m in s.messages if m.startswith("WARNING probe check: loadcell unusable: stuck")]
    armed = [i for i, m in enumerate(s.messages) if m.startswith("armed")]
    assert warn and armed and s.messages.index(warn[0]) < armed[0], s.messages


def test_run_arms_with_a_healthy_cell(tmp_path):
    cfg = make_config(FAST, LOADED, "twin.loadcell.mode=healthy")
    with bench(cfg, "palpation", 0, probe="loadcell") as emu:
        s = session(cfg, emu, tmp_path / "run", seconds=1.0)
        code = s.run()
    assert code == 0 and s.t_armed is not None, s.messages
    ok = [m for m in s.messages if m.startswith("probe check ok: loadcell responds as calibrated")]
    assert ok, s.messages
    assert not any("warning probe sensor" in m for m in s.messages), s.messages
    assert s.summary["rebias"] is not None
