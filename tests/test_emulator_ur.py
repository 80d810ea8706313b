"""The UR controller emulator: RTDE/dashboard wire behaviour (raw sockets) and ur_rtde 1.6.5 against it.

ur_rtde's constructors hold the GIL while they wait for the controller, so every test that uses ur_rtde runs
the emulator in a child process (UrEmulatorProcess). Raw-socket tests run it in-process.
"""

from __future__ import annotations

import math
import socket
import struct
import time

import numpy as np
import pytest

from powersteer.config import Config
from powersteer.emulators.hub import TwinHub
from powersteer.emulators.ur import UrEmulator, free_loopback_host
from powersteer.emulators.ur_process import UrEmulatorProcess
from powersteer.protocols import dashboard as db
from powersteer.protocols import rtde
from powersteer.twin import Twin

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)

rtde_control = pytest.importorskip("rtde_control")
rtde_receive = pytest.importorskip("rtde_receive")

T = rtde.PackageType


def _cfg(generation: str) -> Config:
    cfg = Config()
    cfg.robot.generation = generation
    return cfg


@pytest.fixture
def local_emu(request):
    """An in-process emulator (for raw-socket clients only); param = generation."""
    gen = getattr(request, "param", "e-series")
    twin = Twin(_cfg(gen), "static", 0)
    hub = TwinHub(twin)
    emu = UrEmulator(hub, free_loopback_host())
    emu.start()
    yield emu
    emu.stop()
    hub.stop()


class RawRtde:
    def __init__(self, host: str, port: int = 30004) -> None:
        self.s = socket.create_connection((host, port), timeout=3.0)
        self.dec = rtde.PacketDecoder()
        self.queue: list[rtde.Packet] = []

    def request(self, data: bytes | None, want: int) -> rtde.Packet:
        if data is not None:
            self.s.sendall(data)
        while True:
            while self.queue:
                p = self.queue.pop(0)
                if p.type == want:
                    return p
            self.queue.extend(self.dec.feed(self.s.recv(65536)))

    def close(self) -> None:
        self.s.close()


def test_refuses_non_loopback_host():
    hub = TwinHub(Twin(Config(), "static", 0))
    with pytest.raises(ValueError, match="allow_remote=True"):
        UrEmulator(hub, "192.168.1.142")


@pytest.mark.parametrize("local_emu", ["e-series", "cb3"], indirect=True)
def test_rtde_version_recipes_not_found_and_ids(local_emu):
    gen = local_emu.generation
    c = RawRtde(local_emu.host)
    try:
        v2 = c.request(rtde.encode_request_protocol_version(2), T.REQUEST_PROTOCOL_VERSION)
        assert rtde.decode_accepted(v2.payload)
        major = rtde.decode_urcontrol_version(
            c.request(rtde.encode_get_urcontrol_version(), T.GET_URCONTROL_VERSION).payload)[0]
        assert major == (5 if gen == "e-series" else 3)
        # unknown name -> NOT_FOUND and recipe id 0; ft_raw_wrench exists only on e-Series
        rid, types = rtde.decode_setup_reply(c.request(
            rtde.encode_setup_outputs(["timestamp", "no_such_field", "actual_TCP_pose"], 125.0),
            T.CONTROL_PACKAGE_SETUP_OUTPUTS).payload)
        assert (rid, types) == (0, ["DOUBLE", "NOT_FOUND", "VECTOR6D"])
        rid, types = rtde.decode_setup_reply(c.request(
            rtde.encode_setup_outputs(["ft_raw_wrench", "robot_mode", "runtime_state"], 125.0, trailing_comma=True),
            T.CONTROL_PACKAGE_SETUP_OUTPUTS).payload)
        if gen == "e-series":
            assert (rid, types) == (1, ["VECTOR6D", "INT32", "UINT32"])
        else:
            assert (rid, types) == (0, ["NOT_FOUND", "INT32", "UINT32"])
        # input recipes count 1, 2, 3 in arrival order; a refused one takes no number
        ids = []
        for names in (["input_int_register_0"], ["input_double_register_0", "input_int_register_1"],
                      ["input_double_register_99"], ["input_int_register_24"]):
            ids.append(rtde.decode_setup_reply(c.request(rtde.encode_setup_inputs(names, True),
                                                         T.CONTROL_PACKAGE_SETUP_INPUTS).payload))
        assert [i for i, _ in ids] == [1, 2, 0, 3]
        assert ids[2][1] == ["NOT_FOUND"]
        # a second client cannot take a register the first owns
        c2 = RawRtde(local_emu.host)
        try:
            c2.request(rtde.encode_request_protocol_version(2), T.REQUEST_PROTOCOL_VERSION)
            rid, types = rtde.decode_setup_reply(c2.request(
                rtde.encode_setup_inputs(["input_int_register_0", "input_int_register_30"]),
                T.CONTROL_PACKAGE_SETUP_INPUTS).payload)
            assert (rid, types) == (0, ["IN_USE", "INT32"])
        finally:
            c2.close()
        # input package values land in the registers
        c.s.sendall(rtde.Recipe(2, ("input_double_register_0", "input_int_register_1"), ("DOUBLE", "INT32"))
                    .encode([0.5, 7]))
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and local_emu.in_int[1] != 7:
            time.sleep(0.01)
        assert local_emu.in_int[1] == 7 and local_emu.in_double[0] == 0.5
    finally:
        c.close()


@pytest.mark.parametrize("local_emu", ["e-series", "cb3"], indirect=True)
def test_rtde_stream_rate_max_and_over_max(local_emu):
    """Asking for more than 500 Hz (e-Series) / 125 Hz (CB3) is refused (recipe id 0, the types listed, START
    refused); the maximum itself streams every cycle in controller time, 10 Hz every floor(max / 10) cycles."""
    cap = 500.0 if local_emu.generation == "e-series" else 125.0
    c = RawRtde(local_emu.host)
    try:
        c.request(rtde.encode_request_protocol_version(2), T.REQUEST_PROTOCOL_VERSION)
        for over in (1000.0, cap + 1.0):
            rid, types = rtde.decode_setup_reply(c.request(rtde.encode_setup_outputs(["timestamp"], over),
                                                           T.CONTROL_PACKAGE_SETUP_OUTPUTS).payload)
            assert (rid, types) == (0, ["DOUBLE"])
        assert not rtde.decode_accepted(c.request(rtde.encode_start(), T.CONTROL_PACKAGE_START).payload)
        rid, types = rtde.decode_setup_reply(c.request(rtde.encode_setup_outputs(["timestamp"], cap),
                                                       T.CONTROL_PACKAGE_SETUP_OUTPUTS).payload)
        assert rid == 1
        rec = rtde.Recipe(rid, ["timestamp"], types)
        assert rtde.decode_accepted(c.request(rtde.encode_start(), T.CONTROL_PACKAGE_START).payload)
        stamps = []
        while len(stamps) < 60:
            stamps.append(rec.decode(c.request(None, T.DATA_PACKAGE).payload)["timestamp"])
        d = np.diff(stamps)
        assert np.allclose(d, 1.0 / cap, atol=1e-9), d[:5]
        # 10 Hz: floor(cap / 10) cycles apart
        c.request(rtde.encode_pause(), T.CONTROL_PACKAGE_PAUSE)
        rid, types = rtde.decode_setup_reply(c.request(rtde.encode_setup_outputs(["timestamp"], 10.0),
                                                       T.CONTROL_PACKAGE_SETUP_OUTPUTS).payload)
        c.request(rtde.encode_start(), T.CONTROL_PACKAGE_START)
        c.queue.clear()
        s = [rec.decode(c.request(None, T.DATA_PACKAGE).payload)["timestamp"] for _ in range(4)]
        assert np.allclose(np.diff(s[1:]), math.floor(cap / 10.0) / cap, atol=1e-9)  # CB3: 12/125 = 0.096 s
    finally:
        c.close()


def test_rtde_protocol_v1(local_emu):
    """v1: the 'O' request has no frequency, the reply and the output packages no recipe id."""
    c = RawRtde(local_emu.host)
    try:
        v1 = c.request(rtde.encode_request_protocol_version(1), T.REQUEST_PROTOCOL_VERSION)
        assert rtde.decode_accepted(v1.payload)
        p = c.request(rtde.encode_packet(T.CONTROL_PACKAGE_SETUP_OUTPUTS, b"timestamp,robot_mode"),
                      T.CONTROL_PACKAGE_SETUP_OUTPUTS)
        assert p.payload == b"DOUBLE,INT32"
        c.request(rtde.encode_start(), T.CONTROL_PACKAGE_START)
        u = c.request(None, T.DATA_PACKAGE).payload
        ts, mode = struct.unpack(">di", u)
        assert mode == 7 and ts >= 0.0
        v3 = c.request(rtde.encode_request_protocol_version(3), T.REQUEST_PROTOCOL_VERSION)
        assert not rtde.decode_accepted(v3.payload)
    finally:
        c.close()


@pytest.mark.parametrize("local_emu", ["e-series", "cb3"], indirect=True)
def test_dashboard_replies_and_effects(local_emu):
    s = socket.create_connection((local_emu.host, 29999), timeout=3.0)
    f = s.makefile("rwb")

    def ask(cmd: str) -> str:
        f.write(db.encode_line(cmd))
        f.flush()
        return f.readline().decode().rstrip("\n")

    try:
        assert f.readline().decode().strip() == db.BANNER
        assert ask("robotmode") == "Robotmode: RUNNING"
        assert ask("safetymode") == "Safetymode: NORMAL"
        assert ask("programState") == "STOPPED <unnamed>"
        assert ask("running") == "Program running: false"
        v = db.parse_polyscope_version(ask("PolyscopeVersion"))
        if local_emu.generation == "e-series":
            assert v[0] == 5 and ask("is in remote control") == "true"
            assert ask("safetystatus") == "Safetystatus: NORMAL"
        else:
            assert v[0] == 3 and ask("is in remote control").startswith("could not understand")
        assert ask("power off") == "Powering off"
        assert ask("robotmode") == "Robotmode: POWER_OFF"
        assert ask("power on") == "Powering on"
        assert ask("robotmode") == "Robotmode: IDLE"
        assert ask("brake release") == "Brake releasing"
        assert ask("robotmode") == "Robotmode: RUNNING"
        local_emu.protective_stop()
        assert ask("safetymode") == "Safetymode: PROTECTIVE_STOP"
        assert ask("unlock protective stop") == "Protective stop releasing"
        assert ask("safetymode") == "Safetymode: NORMAL"
        assert ask("load /programs/scan.urp") == "Loading program: /programs/scan.urp"
        assert ask("play") == "Starting program"
        assert ask("programState") == "PLAYING scan.urp"
        assert ask("stop") == "Stopped"
        assert ask("quit") == "Disconnected"
    finally:
        s.close()


# ------------------------------------------------------------------------------------------------
# ur_rtde 1.6.5 against the emulator (child process)
# ------------------------------------------------------------------------------------------------
@pytest.fixture(params=["e-series", "cb3"])
def emu_proc(request):
    gen = request.param
    with UrEmulatorProcess(_cfg(gen), free_loopback_host(), noise=False) as p:
        yield p, gen


def _wait_until(pred, timeout_s: float, period_s: float = 0.005) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(period_s)
    return pred()


def test_ur_rtde_receive_pose_equals_twin(emu_proc):
    p, gen = emu_proc
    r = rtde_receive.RTDEReceiveInterface(p.host)
    try:
        assert r.isConnected()
        # the stream follows controller time (checked before the pause below: after a resume the hub may
        # catch up on a short pause in a burst)
        t0, w0 = r.getTimestamp(), time.monotonic()
        time.sleep(0.3)
        assert r.getTimestamp() - t0 == pytest.approx(time.monotonic() - w0, abs=0.05)
        p.pause()
        time.sleep(0.1)  # the last package of the last cycle has arrived
        ts = r.getTimestamp()
        pose = np.array(r.getActualTCPPose())
        twin_now = p.state()
        p.resume()
        assert ts == pytest.approx(twin_now["t"], abs=1e-9)
        assert np.max(np.abs(pose - twin_now["tcp_pose"])) <= 1e-9
        assert np.max(np.abs(pose - p.pose_at(ts))) <= 1e-9
        assert r.getRobotMode() == 7 and r.getSafetyMode() == 1
    finally:
        r.disconnect()


def test_ur_rtde_control_speedl_speedstop_movel(emu_proc):
    p, gen = emu_proc
    hz = 500.0 if gen == "e-series" else 125.0
    r = rtde_receive.RTDEReceiveInterface(p.host)
    c = rtde_control.RTDEControlInterface(p.host)
    try:
        assert c.isProgramRunning() and p.stats()["program"] == "rtde_control"
        v, a = 0.05, 0.5
        s0 = p.state()
        n = int(hz)  # 1 s of cycles
        for _ in range(n):
            t_start = c.initPeriod()
            assert c.speedL([v, 0, 0, 0, 0, 0], a, 0.0)
            c.waitPeriod(t_start)
        s1 = p.state()
        assert c.speedStop(10.0)
        # speedL keeps the speed (the script's speed thread) until speedStop; then it stops
        moving = np.array(r.getActualTCPSpeed())
        assert abs(moving[0] - v) < 2e-3 or np.linalg.norm(moving) < 1e-3  # sampled before or after the stop
        time.sleep(0.1)
        s2 = p.state()
        assert np.linalg.norm(s2["tcp_twist"][:3]) < 1e-3
        dt = s1["t"] - s0["t"]
        expected = v * dt - v * v / (2 * a)  # constant-acceleration ramp to v
        dx = s1["tcp_pose"][0] - s0["tcp_pose"][0]
        assert dx == pytest.approx(expected, abs=3e-3), (dx, expected, dt)
        assert 0.04 < dx < 0.055  # ~5 cm in ~1 s
        assert abs(s1["tcp_pose"][1] - s0["tcp_pose"][1]) < 2e-4 and abs(s1["tcp_pose"][2] - s0["tcp_pose"][2]) < 2e-4
        # stopping distance at 10 m/s²: v²/2a = 0.125 mm, plus the travel while the stop is on its way: from
        # the state read (a call into the emulator process) through RTDE to the controller and its speedl dead
        # time (twin.robot.speedl_dead_cycles); 40 ms of that at v is 2 mm. Ignoring the stop would travel 5 mm.
        assert s2["tcp_pose"][0] - s1["tcp_pose"][0] < v * v / (2 * 10.0) + v * 0.040
        # moveL to a target 4 cm away, back and down
        target = np.array(r.getActualTCPPose())
        target[:3] += (-0.03, 0.01, -0.02)
        t0 = time.monotonic()
        assert c.moveL(target.tolist(), 0.1, 1.0)
        assert time.monotonic() - t0 > 0.3  # it blocked while the arm moved (0.037 m at 0.1 m/s)
        s3 = p.state()
        assert np.linalg.norm(s3["tcp_pose"][:3] - target[:3]) < 1e-3
        # moveJ back to the start joints
        assert c.moveJ(s0["q"].tolist(), 0.5, 1.0)
        assert np.max(np.abs(p.state()["q"] - s0["q"])) < 1e-3
        # zeroFtSensor: the controller stores the current TCP force as its offset (noise is off)
        time.sleep(0.3)
        before = np.array(r.getActualTCPForce())
        assert c.zeroFtSensor()
        assert np.allclose(p.stats()["ft_offset"], before, atol=0.05)
        assert np.max(np.abs(r.getActualTCPForce())) < 0.05
        counts = p.stats()["commands_seen"]
        assert counts[10] >= n and counts[15] == 1 and counts[3] == 1 and counts[1] == 1 and counts[8] == 1
    finally:
        c.stopScript()
        c.disconnect()
        r.disconnect()


def test_ur_rtde_watchdog_stops_the_robot(emu_proc):
    p, gen = emu_proc
    c = rtde_control.RTDEControlInterface(p.host)
    try:
        assert c.setWatchdog(10.0)
        for _ in range(20):  # kicks and commands keep it alive
            assert c.kickWatchdog()
            time.sleep(0.02)
        for _ in range(25):
            assert c.speedL([0.0, 0.04, 0.0, 0.0, 0.0, 0.0], 1.0, 0.0)
            time.sleep(0.02)
        st = p.stats()
        assert st["watchdog_trips"] == 0 and st["runtime_state"] == 2
        moving = p.state()
        assert moving["tcp_twist"][1] == pytest.approx(0.04, abs=2e-3)
        # silence: after 1/10 Hz the script stops and the arm comes to rest
        assert _wait_until(lambda: p.stats()["watchdog_trips"] == 1, 1.0)
        last_update, trip_t = p.stats()["watchdog_trip"]
        cycle = 1.0 / (500.0 if gen == "e-series" else 125.0)
        assert 0.1 < trip_t - last_update <= 0.1 + cycle + 1e-9  # the first cycle past 1/min_frequency
        time.sleep(0.2)
        rest = p.state()
        assert np.linalg.norm(rest["tcp_twist"]) < 1e-3 and rest["runtime_state"] == 1
        # stopped from 0.04 m/s at the program-stop deceleration (10 m/s²): well under a millimetre past the trip
        assert rest["tcp_pose"][1] - moving["tcp_pose"][1] < 0.04 * (trip_t - moving["t"]) + 1e-3
        assert not c.speedL([0.0, 0.04, 0.0, 0.0, 0.0, 0.0], 1.0, 0.0)  # the program is stopped
    finally:
        c.disconnect()


def test_ur_rtde_upper_range_registers():
    """FLAG_UPPER_RANGE_REGISTERS moves the command protocol to registers 24+; speedL still works."""
    with UrEmulatorProcess(Config(), free_loopback_host(), noise=False) as p:
        flags = rtde_control.RTDEControlInterface.FLAG_UPLOAD_SCRIPT | \
            rtde_control.RTDEControlInterface.FLAG_UPPER_RANGE_REGISTERS
        c = rtde_control.RTDEControlInterface(p.host, 500.0, flags)
        try:
            assert p.stats()["register_offset"] == 24
            for _ in range(50):
                assert c.speedL([0.0, 0.0, 0.02, 0.0, 0.0, 0.0], 1.0, 0.0)
                time.sleep(0.004)
            st = p.stats()
            assert st["in_int"][24] == 10 and st["in_int"][0] == 0
            assert p.state()["tcp_twist"][2] == pytest.approx(0.02, abs=1e-3)
            assert c.speedStop(10.0)
        finally:
            c.stopScript()
            c.disconnect()


def test_tcp_force_is_payload_compensated_in_base_frame():
    """With noise and bias off, the static tool's weight is compensated: actual_TCP_force ~ 0; a hand push
    shows up with the UR sign convention (wrench applied to the tool, base frame)."""
    cfg = Config()
    twin = Twin(cfg, "static", 0)
    twin.set_noise(False)
    twin.wrist.bias = np.zeros(6)
    hub = TwinHub(twin)
    emu = UrEmulator(hub, free_loopback_host())
    for _ in range(50):
        hub.step()
    w = emu._tcp_force_compensated()
    assert np.max(np.abs(w[:3])) < 0.05 and np.max(np.abs(w[3:])) < 0.01
    # a pure force on the raw reading, rotated: the base-frame force equals R @ f
    R = twin.data.site_xmat[twin.world.site_wrist].reshape(3, 3)
    f_s = np.array([1.0, -2.0, 3.0])
    twin.wrist.last_raw = twin.wrist.last_raw + np.concatenate((f_s, np.zeros(3)))
    w2 = emu._tcp_force_compensated()
    assert np.allclose(w2[:3] - w[:3], R @ f_s, atol=1e-9)
    lever = twin.data.site_xpos[twin.world.site_wrist] - twin.data.site_xpos[twin.world.site_tcp]
    assert np.allclose(w2[3:] - w[3:], np.cross(lever, R @ f_s), atol=1e-9)
    # zero_ftsensor on the static arm: the reported force is exactly the change since the zero
    emu.zero_ftsensor()
    assert np.allclose(emu._snapshot(twin.time)["actual_TCP_force"], 0.0, atol=1e-12)
