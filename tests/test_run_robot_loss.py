"""The robot controller goes away while ``powersteer run`` is armed: the emulated bench's child process (the UR
controller, the Robotiq stream and the probe sensor) is killed with SIGKILL while the hand circles.

ur_rtde 1.6.5 reconnects a dropped control interface from its own receive thread and from any command that
fails, so a command into the dead interface raced that thread's reconnect and could crash the process (a
segmentation fault in ``speedStop`` during the shutdown). The run must instead end with exit code 3, one
operator's message (not a programmer's hint), and a summary of the armed seconds: their duration, the metrics and
the sensors' rates over them. The session also loads a gravity calibration file: the log's configuration is the
effective one (the file's parameters), and the operator is told which file and what mass it gives.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import threading
import time
import tomllib

import pytest

from powersteer.calibrate import FILE_FORMAT
from powersteer.devices import ur
from powersteer.hardware import EXIT_FAULT
from powersteer.record import read_metadata
from test_run_helpers import bench, make_config, session, wait_for

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)

pytest.importorskip("rtde_control")


def _calibration_file(path, cfg) -> None:
    """The twin's own tool as a calibration (zeroed at home): 0.48 kg, c_z -70 mm (the default gravity.com_m has
    c_z = 0, the seed did not identify it)."""
    t = cfg.twin.tool
    com = ", ".join(repr(float(x)) for x in t.com_wrist_m)
    path.write_text(f"[meta]\nformat = {FILE_FORMAT!r}\n\n[gravity]\nmodel = \"ten_param\"\nmass_kg = {t.mass_kg!r}\n"
                    f"com_m = [{com}]\nforce_bias_n = [0.0, 0.0, 0.0]\ntorque_bias_nm = [0.0, 0.0, 0.0]\n"
                    "zeroed_at_home = true\n", encoding="utf-8")


def test_the_controller_killed_while_armed_ends_the_run_with_exit_3_and_a_summary(tmp_path):
    cal = tmp_path / "calibration.toml"
    _calibration_file(cal, make_config())
    cfg = make_config("twin.scenario.circles_turns=40", f"gravity.calibration_file={cal}")
    assert cfg.gravity.com_m[2] == 0.0               # the default; the file's value is -0.07
    out = tmp_path / "run"
    emu = bench(cfg, "circles", 0)
    emu.start()
    try:
        s = session(cfg, emu, out)
        th = threading.Thread(target=s.run, daemon=True)
        th.start()
        wait_for(s.armed.is_set, 40.0, "the session to arm")
        emu.call("start_scenario")
        wait_for(lambda: s.loop.last_command is not None and any(s.loop.last_command.twist_list()), 5.0, "motion")
        time.sleep(2.0)
        t_kill = time.monotonic()
        os.kill(emu._proc.pid, signal.SIGKILL)        # the controller (and the sensors behind it) gone at once
        th.join(timeout=30.0)
        assert not th.is_alive(), s.messages
    finally:
        emu.stop()
    armed_s = t_kill - s.t_armed
    print(f"\nkilled {armed_s:.2f} s after arming; the run ended {(s.t_end - t_kill) * 1e3:.0f} ms after the kill: "
          f"{s.exit_reason}")
    assert s.exit_code == EXIT_FAULT
    host = s.host
    assert s.exit_reason.startswith(f"ur: the robot controller at {host} stopped answering (")
    assert "the robot's own watchdog stops it" in s.exit_reason
    assert s.exit_reason.endswith("Check the network cable and the controller (is it on? a pendant message?), then "
                                  "run again")
    assert "reconnect()" not in " ".join(s.messages)
    assert s.messages[-1] == s.exit_reason
    assert 0.0 <= s.t_end - t_kill < 1.0             # noticed at once, not after a stale time-out
    # the summary of the armed seconds
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_code"] == EXIT_FAULT and summary["exit_reason"] == s.exit_reason
    assert summary["run_seconds"] == pytest.approx(armed_s, abs=1.0) and summary["run_seconds"] > 2.0
    m = summary["metrics"]
    assert m is not None and m["scenario"] == "run"
    for role, nominal in (("wrist", cfg.sensors.wrist_rate_hz), ("probe", cfg.sensors.probe_rate_hz)):
        sen = summary["sensors"][role]
        assert sen["rate_over"] == "armed window"
        assert sen["rate_hz"] == pytest.approx(nominal, rel=cfg.run.rate_tolerance), (role, sen)
    # the calibration: said, and the log's configuration is the effective one
    said = [x for x in s.messages if x.startswith("gravity calibration loaded")]
    assert said == [f"gravity calibration loaded from {cal} (gravity.calibration_file): model ten_param, tool mass "
                    "0.480 kg, centre of mass (-12.5, -0.3, -70.0) mm in the sensor frame"]
    logged = tomllib.loads(read_metadata(out / "log.mcap")["config_toml"])
    assert logged["gravity"]["com_m"][2] == -0.07 and logged["gravity"]["calibration_file"] == str(cal)


@pytest.mark.skipif(not hasattr(socket, "TCP_INFO"), reason="the kernel's TCP state is read on Linux only")
@pytest.mark.parametrize(("how", "state"), [("close", "CLOSE_WAIT"), ("reset", "CLOSE")])
def test_the_links_read_the_kernels_state_of_a_connection_the_peer_closed(how, state):
    """What URRobot checks before each call into ur_rtde: a peer's FIN (CLOSE_WAIT) or reset (CLOSE) shows in the
    kernel's TCP state at once, without reading the socket (ur_rtde's threads own it)."""
    with socket.create_server(("127.0.0.1", 0)) as srv, socket.create_server(("127.0.0.1", 0)) as other_srv:
        links = ur.RtdeLinks(srv.getsockname()[1])
        before = ur._socket_inodes()
        lib = socket.create_connection(srv.getsockname())              # "the library's" connection
        other = socket.create_connection(other_srv.getsockname())      # another port: not adopted
        peer, _ = srv.accept()
        try:
            assert links.adopt(before) == 1
            assert links.broken() is None
            if how == "reset":
                peer.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            peer.close()
            t_end = time.monotonic() + 2.0
            while links.broken() is None and time.monotonic() < t_end:
                time.sleep(0.001)
            assert links.broken() == state
        finally:
            for s in (lib, other, peer):
                s.close()
            links.close()
        assert links.socks == []
