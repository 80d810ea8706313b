"""The gravity calibration over the real protocols: the emulated bench (twin behind the UR and Robotiq
emulators, in a child process) driven by URRobot (ur_rtde) and the Robotiq TCP reader, through the same
code as on the twin. About 30 s of real time; skip with POWERSTEER_SKIP_SLOW=1."""

from __future__ import annotations

import os

import numpy as np
import pytest

from powersteer.calibrate import URRig, plan_poses, run_gravity_calibration
from powersteer.config import Config

pytest.importorskip("rtde_control")
pytestmark = [
    pytest.mark.realtime,  # wall-clock emulators: run one at a time (tests/conftest.py)
    pytest.mark.skipif(os.environ.get("POWERSTEER_SKIP_SLOW") == "1",
                       reason="POWERSTEER_SKIP_SLOW=1: the emulated-robot calibration takes ~30 s"),
]


def test_gravity_calibration_on_the_emulated_robot():
    from powersteer.devices.factory import open_wrist
    from powersteer.devices.ur import URRobot
    from powersteer.emulators.system_process import EmulatedSystemProcess, system_ports
    from powersteer.emulators.ur import free_loopback_host

    cfg = Config()
    cfg.calibration.speed = 0.25
    cfg.calibration.accel = 1.0
    cfg.twin.tool.mass_kg = 0.7
    cfg.twin.tool.com_wrist_m = (0.01, -0.02, -0.08)
    plan = plan_poses(cfg, 7, 1)
    host = free_loopback_host(system_ports(cfg))
    with EmulatedSystemProcess(cfg, "static", seed=4, host=host, probe="none", start_after_s=1e6) as emu:
        ep = emu.endpoints()
        robot = URRobot(ep["robot"], cfg, connect_timeout_s=5.0)
        reader = open_wrist(ep["wrist"], cfg).start()
        try:
            reader.wait_for_sample(3.0)
            rig = URRig(robot, reader, ep["wrist"])
            assert rig.robot_name == f"ur:{ep['robot']}"
            cal = run_gravity_calibration(rig, cfg, plan=plan, samples=200, settle_s=0.3, zeroed_at_home=True)
            end_pose = robot.robot_state().tcp_pose
        finally:
            reader.stop()
            robot.close()
    # every pose was reached over RTDE (the measured pose is the commanded one) and read over the ASCII stream
    for r in cal.records:
        assert np.linalg.norm(r.tcp_pose[:3] - r.commanded_pose[:3]) < 1e-3
        assert r.count == 200
    np.testing.assert_allclose(end_pose, plan.poses[-1], atol=1e-3)
    # the sensor was zeroed at home through SET ZRO: the home reading is ~0 (one sample's noise was zeroed)
    assert np.linalg.norm(cal.records[0].mean[:3]) < 1.0
    assert np.linalg.norm(cal.records[1].mean[:3] - cal.records[0].mean[:3]) > 1.0  # the tilt shows the weight
    t = cal.ten_param
    assert t.mass_kg == pytest.approx(0.7, rel=0.01)
    np.testing.assert_allclose(t.com_m, (0.01, -0.02, -0.08), atol=0.002)
    assert cal.holdout_rms_force_n <= 0.2 and cal.holdout_rms_torque_nm <= 0.02
    assert cal.seed.parameters[0] == pytest.approx(0.7 * 9.81, rel=0.01)
