"""The UR controller emulator against UR's RTDE guide, checked with a client written here from the guide.

The client below packs and parses the packages itself (header ``uint16 size, uint8 type``, big-endian, the
payloads of RTDE_REQUEST_PROTOCOL_VERSION 'V', GET_URCONTROL_VERSION 'v', CONTROL_PACKAGE_SETUP_OUTPUTS 'O',
SETUP_INPUTS 'I', START 'S', PAUSE 'P', DATA_PACKAGE 'U'); it does not use ``powersteer.protocols.rtde``. The
UR5 forward kinematics is written here from UR's published DH parameters, independent of the twin's code.
ur_rtde 1.6.5 reads the TCP offset too (its control interface's ``getTCPOffset``; its receive interface has no
TCP-offset getter), against the emulator in a child process.
"""

from __future__ import annotations

import math
import socket
import statistics
import struct
import time

import numpy as np
import pytest

from powersteer.config import Config
from powersteer.emulators.hub import TwinHub
from powersteer.emulators.ur import UrEmulator, free_loopback_host
from powersteer.emulators.ur_process import UrEmulatorProcess
from powersteer.twin import Twin

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)
# ------------------------------------------------------------------------------------------------
# a minimal RTDE client, from the RTDE guide
# ------------------------------------------------------------------------------------------------
V, v_, O, I, S, P, U, M = (ord(c) for c in "VvOISPUM")
#: the guide's data types -> struct codes (all big-endian)
FMT = {"BOOL": "?", "UINT8": "B", "UINT32": "I", "UINT64": "Q", "INT32": "i", "DOUBLE": "d",
       "VECTOR3D": "3d", "VECTOR6D": "6d", "VECTOR6INT32": "6i", "VECTOR6UINT32": "6I"}


class GuideClient:
    def __init__(self, host: str, port: int = 30004) -> None:
        self.sock = socket.create_connection((host, port), timeout=3.0)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def close(self) -> None:
        self.sock.close()

    def send(self, ptype: int, payload: bytes = b"") -> None:
        self.sock.sendall(struct.pack(">HB", 3 + len(payload), ptype) + payload)

    def _exactly(self, n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = self.sock.recv(n - len(buf))
            if not chunk:
                raise ConnectionError("the controller closed the connection")
            buf += chunk
        return buf

    def recv(self) -> tuple[int, bytes]:
        size, ptype = struct.unpack(">HB", self._exactly(3))
        return ptype, self._exactly(size - 3)

    def request(self, ptype: int, payload: bytes = b"", want: int | None = None) -> bytes:
        """Send a package and return the payload of the reply of type ``want`` (text messages are skipped)."""
        self.send(ptype, payload)
        want = ptype if want is None else want
        while True:
            t, body = self.recv()
            if t == want:
                return body
            assert t in (M, U), f"unexpected package type {t!r} while waiting for {want!r}"

    def protocol_version(self, version: int) -> bool:
        return struct.unpack(">B", self.request(V, struct.pack(">H", version)))[0] == 1

    def urcontrol_version(self) -> tuple[int, int, int, int]:
        return struct.unpack(">IIII", self.request(v_))

    def setup_outputs(self, names: list[str], frequency: float) -> tuple[int, list[str]]:
        body = self.request(O, struct.pack(">d", frequency) + ",".join(names).encode("ascii"))
        return body[0], body[1:].decode("ascii").split(",")

    def setup_inputs(self, names: list[str]) -> tuple[int, list[str]]:
        body = self.request(I, ",".join(names).encode("ascii"))
        return body[0], body[1:].decode("ascii").split(",")

    def start(self) -> bool:
        return self.request(S)[0] == 1

    def pause(self) -> bool:
        return self.request(P)[0] == 1

    @staticmethod
    def fmt(types: list[str]) -> str:
        return ">B" + "".join(FMT[t] for t in types)

    def data(self, names: list[str], types: list[str], recipe_id: int) -> dict[str, object]:
        """The next data package, decoded with the recipe's types."""
        while True:
            t, body = self.recv()
            if t == U:
                break
        vals = struct.unpack(self.fmt(types), body)
        assert vals[0] == recipe_id
        out, k = {}, 1
        for name, typ in zip(names, types, strict=True):
            n = int(FMT[typ][0]) if FMT[typ][0].isdigit() else 1
            out[name] = vals[k] if n == 1 else tuple(vals[k:k + n])
            k += n
        return out

    def send_inputs(self, recipe_id: int, types: list[str], values: list[object]) -> None:
        flat: list[object] = []
        for v in values:
            flat.extend(v if isinstance(v, (tuple, list)) else [v])
        self.send(U, struct.pack(self.fmt(types), recipe_id, *flat))


# ------------------------------------------------------------------------------------------------
# UR5 forward kinematics (UR's published DH parameters, standard DH convention)
# ------------------------------------------------------------------------------------------------
UR5_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
UR5_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
UR5_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)


def _rotvec_to_R(r) -> np.ndarray:
    r = np.asarray(r, dtype=float)
    th = float(np.linalg.norm(r))
    if th < 1e-15:
        return np.eye(3)
    k = r / th
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(th) * K + (1.0 - math.cos(th)) * (K @ K)


def _pose_T(pose) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _rotvec_to_R(pose[3:])
    T[:3, 3] = pose[:3]
    return T


def ur5_flange(q) -> np.ndarray:
    """Base -> flange (DH frame 6): the product of Rz(theta) Tz(d) Tx(a) Rx(alpha) over the six joints."""
    T = np.eye(4)
    for th, d, a, al in zip(q, UR5_D, UR5_A, UR5_ALPHA, strict=True):
        ct, st, ca, sa = math.cos(th), math.sin(th), math.cos(al), math.sin(al)
        T = T @ np.array([[ct, -st * ca, st * sa, a * ct],
                          [st, ct * ca, -ct * sa, a * st],
                          [0.0, sa, ca, d],
                          [0.0, 0.0, 0.0, 1.0]])
    return T


def _cfg(generation: str) -> Config:
    cfg = Config()
    cfg.robot.generation = generation
    return cfg


@pytest.fixture(params=["e-series", "cb3"])
def emu(request):
    twin = Twin(_cfg(request.param), "static", 0)
    hub = TwinHub(twin)
    e = UrEmulator(hub, free_loopback_host())
    e.start()
    yield e
    e.stop()
    hub.stop()


RECIPE = ["timestamp", "actual_q", "actual_TCP_pose", "tcp_offset", "tool_output_mode",
          "tool_digital_output0_mode", "tool_digital_output1_mode"]
TOOL = RECIPE[4:]


def _connect(emu: UrEmulator) -> GuideClient:
    c = GuideClient(emu.host)
    assert c.protocol_version(2)
    major = c.urcontrol_version()[0]
    assert major == (5 if emu.generation == "e-series" else 3)
    return c


def test_tcp_pose_is_forward_kinematics_composed_with_tcp_offset(emu):
    """actual_TCP_pose = UR5 FK(actual_q) ∘ tcp_offset within 1 mm, over a moving arm; tcp_offset is the probe
    tip 237.5 mm beyond the flange (twin.tool.wrist_sensor_offset_m + tcp_pos_m z), flange orientation."""
    cfg = emu.hub.twin.cfg
    c = _connect(emu)
    try:
        names = RECIPE[:4]
        rid, types = c.setup_outputs(names, 125.0)
        assert (rid, types) == (1, ["DOUBLE", "VECTOR6D", "VECTOR6D", "VECTOR6D"])
        # the arm moves (a TCP twist in the base frame), so the packages cover a range of joint angles
        emu.hub.call(emu.hub.twin.speedl, np.array([0.03, -0.02, 0.02, 0.1, -0.1, 0.15]), 1.0)
        assert c.start()
        rows = [c.data(names, types, rid) for _ in range(100)]
        c.pause()
        emu.hub.call(emu.hub.twin.speed_stop, 10.0)
    finally:
        c.close()
    tool = cfg.twin.tool
    expected = (0.0, 0.0, tool.wrist_sensor_offset_m + tool.tcp_pos_m[2], 0.0, 0.0, 0.0)
    assert expected[2] == pytest.approx(0.2375)
    q_span = np.ptp([r["actual_q"] for r in rows], axis=0)
    assert np.max(q_span) > 0.01  # the arm did move between the first and the last package
    pos_err, rot_err = [], []
    for r in rows:
        assert np.allclose(r["tcp_offset"], expected, atol=1e-9)
        T = ur5_flange(r["actual_q"]) @ _pose_T(r["tcp_offset"])
        A = _pose_T(r["actual_TCP_pose"])
        pos_err.append(float(np.linalg.norm(T[:3, 3] - A[:3, 3])))
        cos = (np.trace(T[:3, :3].T @ A[:3, :3]) - 1.0) / 2.0
        rot_err.append(math.acos(min(1.0, max(-1.0, cos))))
    print(f"{emu.generation}: FK(actual_q) ∘ tcp_offset vs actual_TCP_pose over {len(rows)} packages: "
          f"max position error {max(pos_err) * 1e3:.2e} mm, max rotation error {max(rot_err):.2e} rad")
    assert max(pos_err) < 1e-3
    assert max(rot_err) < 1e-3


def test_first_package_one_period_after_start(emu):
    """At 125 Hz the first package comes one full 8 ms period after the START acknowledgement, on the recipe's
    cycle boundary counted from the start (controller time: exactly 8 ms), and the rest every 8 ms."""
    c = _connect(emu)
    period = 1.0 / 125.0
    try:
        names = ["timestamp"]
        rid, types = c.setup_outputs(names, 125.0)
        assert rid == 1
        first_wall, gaps_wall = [], []
        for _trial in range(15):  # medians: on a loaded machine single intervals scatter by milliseconds
            c.send(S)
            while True:  # the acknowledgement, then the packages
                t, body = c.recv()
                if t == S:
                    break
            t_ack = time.monotonic()
            assert body[0] == 1
            arrivals, stamps = [], []
            for _ in range(6):
                stamps.append(c.data(names, types, rid)["timestamp"])
                arrivals.append(time.monotonic())
            start_t = emu.rtde.sessions[0].start_t
            # controller time: the first package on the first boundary after the start, the rest one period apart
            assert stamps[0] - start_t == pytest.approx(period, abs=1e-9)
            assert np.allclose(np.diff(stamps), period, atol=1e-9)
            first_wall.append(arrivals[0] - t_ack)
            gaps_wall.extend(np.diff(arrivals).tolist())
            assert c.pause()
    finally:
        c.close()
    first = statistics.median(first_wall)
    gap = statistics.median(gaps_wall)
    print(f"{emu.generation} at 125 Hz: START ack -> first package {first * 1e3:.3f} ms (median of "
          f"{len(first_wall)}; all {[round(x * 1e3, 3) for x in first_wall]}), package to package "
          f"{gap * 1e3:.3f} ms (median of {len(gaps_wall)})")
    assert first == pytest.approx(period, abs=0.5e-3)
    assert gap == pytest.approx(period, abs=0.5e-3)


def test_tool_output_modes_read_back(emu):
    """e-Series (5.2+): the three tool-mode outputs are UINT8 and read back what the inputs of the same names set
    (from digital outputs, sinking); CB3 (3.x) does not know them (NOT_FOUND, recipe refused)."""
    c = _connect(emu)
    try:
        rid, types = c.setup_outputs(RECIPE, 125.0)
        if emu.generation == "cb3":
            assert rid == 0 and types[4:] == ["NOT_FOUND"] * 3 and types[:4] == ["DOUBLE"] + ["VECTOR6D"] * 3
            return
        assert rid == 1 and types == ["DOUBLE", "VECTOR6D", "VECTOR6D", "VECTOR6D", "UINT8", "UINT8", "UINT8"]
        assert c.start()
        row = c.data(RECIPE, types, rid)
        assert [row[n] for n in TOOL] == [0, 1, 1]
        in_id, in_types = c.setup_inputs(TOOL)
        assert in_id == 1 and in_types == ["UINT8"] * 3
        c.send_inputs(in_id, in_types, [1, 2, 3])
        deadline = time.monotonic() + 2.0
        while True:
            row = c.data(RECIPE, types, rid)
            if [row[n] for n in TOOL] == [1, 2, 3] or time.monotonic() > deadline:
                break
        assert [row[n] for n in TOOL] == [1, 2, 3]
        c.send_inputs(in_id, in_types, [1, 7, 3])  # 7 is no digital output mode: ignored
        for _ in range(10):
            row = c.data(RECIPE, types, rid)
        assert [row[n] for n in TOOL] == [1, 2, 3]
        assert any("tool mode 7" in m for m in emu.messages)
    finally:
        c.close()


def test_frequency_above_the_maximum_is_refused(emu):
    """Above 500 Hz (e-Series) / 125 Hz (CB3) the setup is refused (recipe id 0, the types listed) and START with
    no valid recipe is refused; the maximum itself is accepted (see rtde_server for the guide's words)."""
    cap = 500.0 if emu.generation == "e-series" else 125.0
    c = _connect(emu)
    try:
        assert c.setup_outputs(["timestamp", "actual_q"], cap + 1.0) == (0, ["DOUBLE", "VECTOR6D"])
        assert c.setup_outputs(["timestamp"], 0.5) == (0, ["DOUBLE"])
        assert not c.start()
        assert c.setup_outputs(["timestamp"], cap) == (1, ["DOUBLE"])
        assert c.start()
        stamps = [c.data(["timestamp"], ["DOUBLE"], 1)["timestamp"] for _ in range(5)]
        assert np.allclose(np.diff(stamps), 1.0 / cap, atol=1e-9)
    finally:
        c.close()


# ------------------------------------------------------------------------------------------------
# ur_rtde 1.6.5 (the emulator in a child process: ur_rtde holds the GIL while it connects)
# ------------------------------------------------------------------------------------------------
def test_ur_rtde_reads_the_tcp_offset():
    """ur_rtde's RTDEControlInterface.getTCPOffset() (command 40: the script writes get_tcp_offset() to output
    double registers 0..5) reads the probe tip 237.5 mm beyond the flange; setTcp (29) is acknowledged and
    logged, and leaves the TCP as it is (the twin's TCP is its tool's)."""
    rtde_control = pytest.importorskip("rtde_control")
    cfg = Config()
    with UrEmulatorProcess(cfg, free_loopback_host(), noise=False) as p:
        c = rtde_control.RTDEControlInterface(p.host)
        try:
            offset = c.getTCPOffset()
            assert np.allclose(offset, [0.0, 0.0, 0.2375, 0.0, 0.0, 0.0], atol=1e-9), offset
            assert c.setTcp([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
            assert np.allclose(c.getTCPOffset(), offset, atol=1e-12)
            assert any("setTcp" in m and "not modelled" in m for m in p.stats()["messages"])
        finally:
            c.stopScript()
            c.disconnect()
