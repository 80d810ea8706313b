"""Test-suite layout: tests that run against wall-clock emulators are marked ``realtime``.

Those tests drive the emulated bench (a UR controller, Robotiq and probe sensors served in real time by
another process) and judge timing (stale samples, watchdogs, re-connects, rates). On a 2-core machine they
must not share the cores with a second pytest worker, so ``make test`` runs the rest in parallel first and
then these one at a time (``-m realtime``); see the Makefile.
"""

from __future__ import annotations

import pytest

#: files whose tests talk to real-time emulators
REALTIME_FILES = frozenset(
    {
        "test_run_e2e.py",
        "test_run_faults.py",
        "test_run_rebias.py",
        "test_run_startup.py",
        "test_emulate_cli.py",
        "test_emulator_ur.py",
        "test_emulator_sensors.py",
        "test_device_ur.py",
        "test_device_robotiq_tcp.py",
        "test_device_robotiq_serial.py",
        "test_device_variense.py",
        "test_device_loadcell.py",
        "test_calibrate_emulated.py",
        "test_faults_matrix.py",
        "test_probe_pairs_robot.py",
        "test_crash_recording.py",
        "test_run_sigkill.py",
        "test_probe_check_bench.py",
        "test_run_robot_loss.py",
    }
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in REALTIME_FILES:
            item.add_marker(pytest.mark.realtime)
