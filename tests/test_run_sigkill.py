"""Crash-safe recording of ``powersteer run`` (issue 8): the run, guiding the emulated robot, is killed with SIGKILL
(no handler can run) while the hand pulls; its MCAP log is read back up to the last second before the kill.

Two real processes, as on the bench: ``powersteer emulate`` (the UR controller, the Robotiq and the probe sensor in
real time) and ``powersteer run`` against it. Both stamp with the system-wide monotonic clock, so the kill time of
this process is on the log's time axis. What a kill -9 may lose is the open MCAP chunk, flushed at least every
``record.flush_interval_s`` of log time (0.5 s): everything up to one second before the kill must be there.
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


def _pump(stream, sink: list[str]) -> None:
    def run() -> None:
        for line in stream:
            sink.append(line)

    threading.Thread(target=run, daemon=True).start()


def _wait_for(sink: list[str], text: str, timeout_s: float, proc) -> None:
    t_end = time.monotonic() + timeout_s
    while not any(text in line for line in sink):
        if proc.poll() is not None or time.monotonic() > t_end:
            raise AssertionError(f"no {text!r} within {timeout_s} s; got:\n{''.join(sink[-20:])}")
        time.sleep(0.05)


def test_sigkill_of_powersteer_run_keeps_the_log_up_to_the_last_second(tmp_path):
    cfg = make_config()
    over = [a for o in (*TEST_OVERRIDES, "twin.scenario.circles_turns=40") for a in ("--set", o)]
    host = free_loopback_host(system_ports(cfg))
    emu = subprocess.Popen([*CLI, "emulate", "--scenario", "circles", "--host", host, "--start-after", "3.5", "--json",
                            *over], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    run = None
    err: list[str] = []
    try:
        ep = json.loads(emu.stdout.readline())
        run = subprocess.Popen([*CLI, "run", "--robot", host, "--wrist", ep["wrist"], "--probe", ep["probe"], "--yes",
                                "--no-plots", "--out", str(tmp_path), *over],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
        _pump(run.stderr, err)
        _wait_for(err, "armed: hand guiding on", 60.0, run)
        t_armed_seen = time.monotonic()
        time.sleep(5.0)                       # the hand starts ~1 s after arming and circles
        t_kill = time.monotonic()
        run.send_signal(signal.SIGKILL)
        assert run.wait(timeout=20.0) == -signal.SIGKILL
    finally:
        for p in (run, emu):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
        emu.wait(timeout=20.0)

    log = read_log(tmp_path / "log.mcap")
    assert not log.complete and log.error              # no footer: the process had no chance to close the file
    c = log["/control/command"]
    tc = np.asarray(c.t, dtype=float)
    tw = np.asarray(c["twist"], dtype=float)
    ev = log["/events"]
    t_arm = float(ev.t[list(ev["text"]).index("armed")])
    lost_s = t_kill - tc[-1]
    print(f"\nSIGKILL {t_kill - t_arm:.2f} s after arming: the log ends {lost_s * 1e3:.0f} ms before the kill "
          f"(record.flush_interval_s = {cfg.record.flush_interval_s:g} s); {len(tc)} commands, "
          f"{len(log['/wrist/raw'])} wrist and {len(log['/probe/raw'])} probe samples read back")
    # the log reaches to within one second of the kill, and the arming this process saw is in it
    assert 0.0 <= lost_s <= 1.0, lost_s
    assert t_arm <= t_armed_seen
    # what is there is whole: cycles in order, finite, at the control rate up to the cut
    assert np.all(np.diff(tc) > 0) and np.isfinite(tw).all()
    period = cfg.control.period_s
    armed = tc > t_arm
    assert np.median(np.diff(tc[armed])) == pytest.approx(period, rel=0.05)
    assert armed.sum() * period >= 0.8 * (tc[-1] - t_arm)   # no stretch of cycles missing before the cut
    # it was guiding the robot when it died: the last second in the log has real motion commands
    speed = np.linalg.norm(tw[:, :3], axis=1)
    assert speed[tc > tc[-1] - 1.0].max() > 0.02
    # the sensor streams and the robot state are there to the same second
    for topic in ("/wrist/raw", "/probe/raw", "/robot/state"):
        t = np.asarray(log[topic].t, dtype=float)
        assert t_kill - t[-1] <= 1.0, (topic, t_kill - t[-1])
