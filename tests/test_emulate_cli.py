"""``powersteer emulate`` and ``powersteer run --dry-run`` as two real processes, stopped with Ctrl-C (SIGINT).

The hand of ``circles`` starts 3.5 s after the run's control script starts (``--start-after 3.5``: after the
rebias, which refuses a moving hand), so the dry run's would-be commands are large while the robot, which only
ever gets zero speedL, stays where it is.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from powersteer.emulators.system_process import system_ports
from powersteer.emulators.ur import free_loopback_host
from powersteer.record import read_log
from test_run_helpers import TEST_OVERRIDES, make_config

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)

pytest.importorskip("rtde_control")

CLI = [sys.executable, "-m", "powersteer.cli"]


def _lines(stream, sink: list[str]) -> threading.Thread:
    def pump() -> None:
        for line in stream:
            sink.append(line)

    th = threading.Thread(target=pump, daemon=True)
    th.start()
    return th


def _wait_for(sink: list[str], text: str, timeout_s: float) -> None:
    t_end = time.monotonic() + timeout_s
    while not any(text in line for line in sink):
        if time.monotonic() > t_end:
            raise AssertionError(f"no {text!r} within {timeout_s} s; got:\n{''.join(sink)}")
        time.sleep(0.05)


def test_emulate_then_dry_run_then_ctrl_c(tmp_path):
    over = [a for o in TEST_OVERRIDES for a in ("--set", o)]
    host = free_loopback_host(system_ports(make_config()))
    emu = subprocess.Popen([*CLI, "emulate", "--scenario", "circles", "--host", host, "--start-after", "3.5", "--json",
                            *over], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    run = None
    try:
        ep = json.loads(emu.stdout.readline())
        assert ep["robot"] == host and ep["wrist"] == f"robotiq-tcp:{host}:63351"
        assert ep["probe"].startswith("variense:/")
        assert ep["run_command"] == (f"powersteer run --robot {host} --wrist {ep['wrist']} --probe {ep['probe']}")
        run = subprocess.Popen([*CLI, "run", "--robot", host, "--wrist", ep["wrist"], "--probe", ep["probe"],
                                "--dry-run", "--json", "--no-plots", "--out", str(tmp_path), *over],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
        err: list[str] = []
        _lines(run.stderr, err)
        _wait_for(err, "armed: hand guiding on", 30.0)
        time.sleep(4.0)                       # the hand starts ~1 s after arming and pulls
        run.send_signal(signal.SIGINT)
        out, _ = run.communicate(timeout=20.0)
        assert run.returncode == 0, "".join(err)
        assert "Traceback" not in "".join(err)
        assert any("dry run: no motion" in e for e in err)
        assert any(line.startswith("[armed]") and "(dry run)" in line for line in err)   # the status line
        summary = json.loads(out)
    finally:
        for p in (run, emu):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
        emu_rc = emu.wait(timeout=20.0)
    assert emu_rc == 0 and "stopped" in emu.stderr.read()
    assert summary["dry_run"] is True and summary["exit_code"] == 0
    loop = summary["loop"]
    assert 0.8 * 500 * summary["run_seconds"] < loop["cycles"] - 0 and loop["cycles"] > 1500
    log = read_log(tmp_path / "log.mcap")
    assert log.complete                                          # the log was closed cleanly after SIGINT
    ev = list(log["/events"]["text"])
    assert "armed" in ev and ev[-1].startswith("stop")
    c, st = log["/control/command"], log["/robot/state"]
    t_arm = float(log["/events"].t[ev.index("armed")])
    would = np.linalg.norm(np.asarray(c["twist"])[np.asarray(c.t) > t_arm, :3], axis=1)
    pose = np.asarray(st["tcp_pose"])[np.asarray(st.t) > t_arm, :3]
    print(f"\ndry run: would-be |v| up to {would.max() * 1e3:.1f} mm/s; robot moved "
          f"{np.ptp(pose, axis=0).max() * 1e6:.1f} um")
    tc = np.asarray(c.t)[np.asarray(c.t) > t_arm]
    would_path = float(np.sum(would[1:] * np.diff(tc)))
    print(f"would-be path {would_path * 1e3:.0f} mm")
    assert would.max() > 0.02 and would_path > 0.05     # the loop wanted to move several cm ...
    # ... and the robot did not: what is left is the twin servo's give under the hand's pull (< 1 mm)
    assert np.ptp(pose, axis=0).max() < 1e-3


def test_emulate_refuses_a_lan_address():
    r = subprocess.run([*CLI, "emulate", "--host", "10.11.12.13"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "--allow-remote" in r.stderr and "Traceback" not in r.stderr
