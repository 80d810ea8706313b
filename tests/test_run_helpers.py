"""Shared helpers of the ``powersteer run`` tests (no tests here): the emulated bench in a child process, sessions."""

from __future__ import annotations

import io
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from powersteer.config import load_config
from powersteer.emulators.system_process import EmulatedSystemProcess, system_ports
from powersteer.emulators.ur import free_loopback_host
from powersteer.hardware import RunSession

#: Short start-up (100 bias samples, 2 s at the probe's 50 Hz) and stale thresholds that tolerate the
#: 10-25 ms scheduling gaps of a shared, loaded 2-core test machine (the defaults, 25/50 ms, are for a
#: real-time host; the fault tests measure the stop relative to whichever threshold is configured). The rate
#: check's tolerance is widened likewise (a 1 s window with a 0.2 s stall reads 80 Hz); the check itself is
#: tested with a rate that is off by a factor of 5.
TEST_OVERRIDES = ["bias.samples=100", "safety.wrist_stale_s=0.1", "safety.probe_stale_s=0.2",
                  "run.rate_tolerance=0.4"]


def make_config(*extra: str):
    return load_config(None, [*TEST_OVERRIDES, *extra])


def bench(cfg, scenario: str, seed: int = 0, **kw: Any) -> EmulatedSystemProcess:
    """An emulated bench on a free loopback address whose hand waits for ``start_scenario``."""
    kw.setdefault("start_after_s", 1e6)
    return EmulatedSystemProcess(cfg, scenario, seed, host=free_loopback_host(system_ports(cfg)), **kw)


def session(cfg, emu: EmulatedSystemProcess, out: Path, **kw: Any) -> RunSession:
    ep = emu.endpoints()
    kw.setdefault("yes", True)
    kw.setdefault("plots", False)
    kw.setdefault("stream", io.StringIO())
    return RunSession(cfg, ep["robot"], wrist=ep["wrist"], probe=ep["probe"], out_dir=out, **kw)


def armed_window(log: dict) -> tuple[float, float]:
    """From the 'armed' event to the last command."""
    ev = log["/events"]
    t_arm = float(ev.t[list(ev["text"]).index("armed")])
    return t_arm, float(log["/control/command"].t[-1])


def cmd_speed(log: dict) -> tuple[np.ndarray, np.ndarray]:
    c = log["/control/command"]
    return np.asarray(c.t), np.linalg.norm(np.asarray(c["twist"])[:, :3], axis=1)


def wait_for(pred: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll ``pred`` every 20 ms until it is true; fail the test after ``timeout_s`` naming ``what``."""
    t_end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.02)
