"""Crash-safe recording: ``powersteer sim`` killed with SIGKILL keeps its log up to the last flush; SIGTERM and
SIGINT stop the robot first (a zero command is the last one recorded) and then close the log."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from powersteer.config import load_config
from powersteer.record import read_log

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)

CFG = load_config()
_PROGRESS = re.compile(r"\]\s+([0-9.]+)/")


class SimProcess:
    """``powersteer sim`` paced to the wall clock, its scenario time read from the progress lines."""

    def __init__(self, out):
        env = dict(os.environ, MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "powersteer.cli", "sim", "--scenario", "circles", "--seconds", "60", "--realtime",
             "--no-plots", "--out", str(out), "--set", "bias.samples=100", "--set", "twin.scenario.circles_turns=40"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True,
            # SIGINT at its default in the child, as from a terminal: a background job of a non-interactive shell
            # (nohup, `cmd &` in a script) starts with SIGINT ignored, which the child would inherit and keep
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        self.t_scenario = -1.0
        self.err: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stderr:
            self.err.append(line)
            m = _PROGRESS.search(line)
            if m:
                self.t_scenario = float(m.group(1))

    def wait_scenario(self, t, timeout_s=60.0):
        t_end = time.monotonic() + timeout_s
        while self.t_scenario < t:
            if self.proc.poll() is not None or time.monotonic() > t_end:
                self.proc.kill()
                raise AssertionError("powersteer sim did not get going: " + "".join(self.err[-5:]))
            time.sleep(0.02)

    def finish(self, timeout_s=20.0):
        try:
            return self.proc.wait(timeout=timeout_s)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()


def _scenario_window(log):
    ev = log["/events"]
    t_arm = float(ev.t[list(ev["text"]).index("armed")])
    c = log["/control/command"]
    return t_arm, np.asarray(c.t), np.asarray(c["twist"]), list(c["reasons"])


def test_sigkill_mid_run_keeps_the_log_up_to_the_last_second(tmp_path):
    sim = SimProcess(tmp_path)
    sim.wait_scenario(2.5)
    time.sleep(0.3)
    t_seen = sim.t_scenario  # the scenario reached at least this far before the kill
    sim.proc.send_signal(signal.SIGKILL)
    assert sim.finish() == -signal.SIGKILL
    log = read_log(tmp_path / "log.mcap")
    assert not log.complete and log.error  # no footer: killed
    t_arm, tc, tw, _ = _scenario_window(log)
    # everything up to the last flush (record.flush_interval_s of log time) is there, in order, finite
    assert tc[-1] - t_arm >= t_seen - 1.0, (tc[-1] - t_arm, t_seen)
    assert np.all(np.diff(tc) > 0) and np.isfinite(tw).all()
    period = CFG.control.period_s
    assert np.allclose(np.diff(tc), period, atol=1e-9)  # no cycle missing before the cut
    assert len(log["/wrist/raw"]) > 100 and len(log["/truth"]) > 1000
    assert log.metadata["scenario"] == "circles"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_stop_the_robot_then_close_the_log(tmp_path, sig):
    sim = SimProcess(tmp_path)
    sim.wait_scenario(2.0)
    sim.proc.send_signal(sig)
    assert sim.finish() == 130, "".join(sim.err[-5:])
    log = read_log(tmp_path / "log.mcap")
    assert log.complete, log.error
    t_arm, tc, tw, reasons = _scenario_window(log)
    speed = np.linalg.norm(tw[:, :3], axis=1)
    assert speed[(tc > t_arm + 1.0) & (tc < tc[-1] - 0.1)].max() > 0.05  # it was moving
    # the last command recorded is the stop: zero, not armed, after every other command
    assert np.all(tw[-1] == 0.0) and reasons[-1] == ["not_armed"] and tc[-1] >= tc[:-1].max()
    ev = log["/events"]
    assert ev["text"][-1].startswith("stop: KeyboardInterrupt") and "speed_stop sent" in ev["text"][-1]
    assert float(ev.t[-1]) == pytest.approx(tc[-1])
