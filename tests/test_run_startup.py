"""``powersteer run`` refuses to start, with a clear message and a non-zero exit, when a device is not right.

In-process sessions against the emulated bench (child process) and the CLI as a subprocess (no traceback).
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from powersteer.emulators.system_process import system_ports
from powersteer.emulators.ur import free_loopback_host
from powersteer.hardware import EXIT_STARTUP, EXIT_USAGE, RunSession
from test_run_helpers import TEST_OVERRIDES, bench, make_config, session

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)

pytest.importorskip("rtde_control")


def _cli(*args: str, timeout: float = 40.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "powersteer.cli", "run", *args], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


def test_refusals_against_the_bench(tmp_path):
    cfg = make_config("run.first_sample_timeout_s=1.5")
    with bench(cfg, "static", 0) as emu:
        ep = emu.endpoints()
        # a silent wrist sensor (link up, no frames): refused at the first-sample check, naming the sensor
        emu.call("wrist.mute", True)
        s = session(cfg, emu, tmp_path / "silent")
        t0 = time.monotonic()
        assert s.run() == EXIT_STARTUP
        assert time.monotonic() - t0 < 1.5 + 2.0
        assert "wrist sensor" in s.exit_reason and ep["wrist"] in s.exit_reason
        assert "no sample within 1.5 s" in s.exit_reason and "streaming" in s.exit_reason
        emu.call("wrist.mute", False)
        # a sensor that streams at another rate than configured (100 Hz sent, 500 Hz expected)
        fast = make_config("run.first_sample_timeout_s=1.5", "sensors.wrist_rate_hz=500")
        s = session(fast, emu, tmp_path / "rate")
        assert s.run() == EXIT_STARTUP
        assert "streams at 100.0 Hz, configured sensors.wrist_rate_hz = 500 Hz" in s.exit_reason
        # no robot at the address (the sensors are fine): the UR probe names the port and the fix
        nobody = free_loopback_host(system_ports(cfg))
        s = RunSession(cfg, nobody, wrist=ep["wrist"], probe=ep["probe"], out_dir=tmp_path / "norobot", yes=True,
                       plots=False, stream=__import__("io").StringIO())
        assert s.run() == EXIT_STARTUP
        assert f"{nobody}:29999" in s.exit_reason and "connection refused" in s.exit_reason
        assert "is the robot on" in s.exit_reason
        # the robot in a protective stop: connected, then refused before anything moves
        emu.call("ur.protective_stop")
        pose0 = emu.call("robot_state")["tcp_pose"]
        s = session(cfg, emu, tmp_path / "pstop")
        assert s.run() == EXIT_STARTUP
        assert "PROTECTIVE_STOP" in s.exit_reason and "unlock protective stop" in s.exit_reason
        assert s.host in s.exit_reason
        assert abs(emu.call("robot_state")["tcp_pose"] - pose0).max() < 1e-6
        assert s.armed.is_set() is False


def test_cli_refusals_have_no_traceback(tmp_path):
    over = [a for o in TEST_OVERRIDES for a in ("--set", o)]
    # a missing probe device path: refused before anything is opened
    r = _cli("--robot", "127.0.0.1", "--probe", "variense:/dev/powersteer-no-such-tty", "--yes",
             "--out", str(tmp_path / "a"), *over)
    assert r.returncode == EXIT_STARTUP
    assert "probe sensor variense:/dev/powersteer-no-such-tty: no device at /dev/powersteer-no-such-tty" in r.stderr
    assert "plugged in" in r.stderr and "--probe none" in r.stderr
    # no terminal to confirm on and no --yes: no motion without consent
    r = _cli("--robot", "127.0.0.1", "--probe", "none", "--out", str(tmp_path / "b"), *over)
    assert r.returncode == EXIT_STARTUP
    assert "without confirmation" in r.stderr and "--yes" in r.stderr and "--dry-run" in r.stderr
    # a malformed sensor spec is a usage error
    r = _cli("--robot", "127.0.0.1", "--wrist", "robotiq-tcp:host:99999", "--yes", "--out", str(tmp_path / "c"))
    assert r.returncode == EXIT_USAGE and "port '99999'" in r.stderr
    # nothing at the robot's address: the wrist stream (through the robot) is checked first and named
    host = free_loopback_host(system_ports(make_config()))
    r = _cli("--robot", host, "--probe", "none", "--yes", "--out", str(tmp_path / "d"), *over,
             "--set", "run.first_sample_timeout_s=1.0")
    assert r.returncode == EXIT_STARTUP
    assert f"wrist sensor robotiq-tcp:{host}:63351: no sample within 1.0 s" in r.stderr
    for res in (r,):
        assert "Traceback" not in res.stderr
