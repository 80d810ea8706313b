"""The Robotiq serial emulator's Modbus RTU side, seen from an independent client (minimalmodbus + pyserial).

The frames the client does not make itself (a bad CRC, counts the client refuses to send, another slave id
written raw) and the stream frames are built and checked here from the Modbus specification and the
manual's layout (protocols.md §2.2), not with the project's codec. The reader's identity read at start is
checked at the end.
"""

from __future__ import annotations

import os
import queue
import struct
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import minimalmodbus
import numpy as np
import pytest

from device_helpers import fast_devices, hub_fixture, quiet, reader_on, wait_until
from powersteer.devices.robotiq import RobotiqSerialReader, RobotiqTcpReader
from powersteer.emulators.pty import PtyPort
from powersteer.emulators.sensors import RobotiqSerialEmulator

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)


hub = hub_fixture(seed=7)

REPLY_TIMEOUT_S = 0.3  # the client's wait for a reply; a pty answers within milliseconds
STANDARD_GRAVITY = 9.80665


# ----------------------------------------------------------------------------- helpers written from the spec
def crc16(data: bytes) -> bytes:
    """CRC-16/MODBUS (init 0xFFFF, reflected polynomial 0xA001), low byte first as RTU sends it."""
    crc = 0xFFFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return bytes((crc & 0xFF, crc >> 8))


def rtu(*body: int) -> bytes:
    b = bytes(body)
    return b + crc16(b)


def read_request(slave: int, start: int, count: int) -> bytes:
    return rtu(slave, 0x03, start >> 8, start & 0xFF, count >> 8, count & 0xFF)


def s16(v: int) -> int:
    return v - 0x10000 if v >= 0x8000 else v


def counts(wrench) -> list[int]:
    """The manual's scaling: forces x100, torques x1000, to the nearest count."""
    return [round(float(v) * 100) for v in wrench[:3]] + [round(float(v) * 1000) for v in wrench[3:]]


def stream_frames(data: bytes) -> list[tuple[int, ...]]:
    """Split bytes that must be nothing but 16-byte stream frames; each is checked (header, CRC over 14)."""
    assert len(data) % 16 == 0, f"{len(data)} bytes is not a whole number of 16-byte frames"
    out = []
    for i in range(0, len(data), 16):
        f = data[i : i + 16]
        assert f[:2] == b"\x20\x4e" and crc16(f[:14]) == f[14:], f"bad stream frame {f.hex(' ')}"
        out.append(struct.unpack("<6h", f[2:14]))
    return out


def read_raw(ser, seconds: float) -> bytes:
    out = bytearray()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        out += ser.read(max(ser.in_waiting, 1))
    return bytes(out)


def drain(q) -> list:
    got = []
    while True:
        try:
            got.append(q.get_nowait())
        except queue.Empty:
            return got


@pytest.fixture
def emu(hub):
    e = RobotiqSerialEmulator(hub).start()
    yield e
    e.close()


@pytest.fixture
def client(emu):
    ins = minimalmodbus.Instrument(emu.path, 9, close_port_after_each_call=False)
    ins.serial.baudrate = 19200
    ins.serial.timeout = REPLY_TIMEOUT_S
    ins.clear_buffers_before_each_transaction = True
    yield ins
    ins.serial.close()


# ----------------------------------------------------------------------------- function 3
def test_wrench_registers_equal_the_twins_wrench_held_still(hub, client):
    q = hub.subscribe("wrist")
    try:
        with quiet(hub):
            time.sleep(0.05)
            before = drain(q)[-1].wrench_sensor.copy()
            regs = client.read_registers(180, 6)
            time.sleep(0.05)
            after = drain(q)[-1].wrench_sensor.copy()
    finally:
        hub.unsubscribe("wrist", q)
    assert np.array_equal(before, after)  # held still, noise off: the wrench is constant
    got = [s16(r) for r in regs]
    assert got == counts(before)
    assert -550 < got[2] < -400  # the tool's weight along the sensor's -z: about -4.7 N = -470 counts


def test_wrench_registers_follow_the_noisy_twin_within_one_sample(hub, client):
    q = hub.subscribe("wrist")
    seen = set()
    try:
        time.sleep(0.05)
        recent = drain(q)[-2:]
        for _ in range(20):
            regs = tuple(s16(r) for r in client.read_registers(180, 6))
            time.sleep(0.025)
            new = drain(q)
            # the read saw the newest sample the emulator had: one of the last two before it or the first after
            window = [tuple(counts(s.wrench_sensor)) for s in recent + new[:1]]
            assert regs in window, (regs, window)
            seen.add(regs)
            recent = (recent + new)[-2:]
    finally:
        hub.unsubscribe("wrist", q)
    assert len(seen) >= 10  # the sensor noise (0.3 N) changes the counts from sample to sample


def test_accelerometer_reads_gravity_in_the_sensor_frame(hub, client):
    regs = [s16(r) for r in client.read_registers(190, 3)]
    tw = hub.twin
    R = hub.call(lambda: tw.data.site_xmat[tw.world.site_wrist].reshape(3, 3).copy())
    g = tw.model.opt.gravity
    expect = R.T @ -g / STANDARD_GRAVITY * 1000.0  # an accelerometer at rest reads +1 g upwards
    assert np.abs(np.array(regs) - expect).max() <= 0.5
    assert abs(np.linalg.norm(regs) - np.linalg.norm(g) / STANDARD_GRAVITY * 1000.0) < 1.5


def test_identity_registers_decode_as_robotiqs_driver_prints_them(client, emu):
    sn = client.read_registers(510, 4)
    # rq_sensor_com.cpp: "%c%c%c-%.4lu" of 510 hi, 510 lo, 511 hi and the 32-bit (513 << 16 | 512)
    text = f"{chr(sn[0] >> 8)}{chr(sn[0] & 0xFF)}{chr(sn[1] >> 8)}-{sn[3] << 16 | sn[2]:04d}"
    assert text == emu.serial_number == "EMU-0001"
    assert client.read_register(514) == emu.production_year == 2020
    fw = client.read_registers(500, 3)
    fw_text = (f"{chr(fw[0] >> 8)}{chr(fw[0] & 0xFF)}{chr(fw[1] >> 8)}-"
               f"{fw[1] & 0xFF}.{fw[2] >> 8}.{fw[2] & 0xFF}")
    assert fw_text == "FTS-3.0.2" and fw[0] >> 8 == ord("F")  # the ROS driver's sensor detection
    assert client.read_registers(510, 5) == [*sn, 2020]  # one read across serial number and year


# ----------------------------------------------------------------------------- exceptions and silence
@pytest.mark.parametrize("start, count", [(186, 1), (184, 4), (179, 2), (193, 1), (410, 1), (509, 2), (515, 1),
                                          (0, 1)])
def test_unmapped_registers_answer_exception_2(client, start, count):
    with pytest.raises(minimalmodbus.IllegalRequestError, match="illegal data address"):
        client.read_registers(start, count)


def test_bad_counts_answer_exception_3_and_other_functions_exception_1(client):
    ser = client.serial
    for count in (0, 126):  # minimalmodbus refuses to send these: written raw
        ser.reset_input_buffer()
        ser.write(read_request(9, 180, count))
        assert ser.read(5) == rtu(9, 0x83, 3)
    with pytest.raises(minimalmodbus.IllegalRequestError, match="illegal function"):
        client.read_register(180, functioncode=4)  # input registers: not what this sensor serves


def test_bad_crc_and_other_slave_ids_get_no_answer(client, emu):
    ser = client.serial
    good = read_request(9, 180, 6)
    for frame in (good[:-1] + bytes([good[-1] ^ 0x01]),  # bad CRC
                  read_request(5, 180, 6),  # another slave, valid CRC
                  read_request(0, 180, 6)):  # broadcast: a read cannot be broadcast
        ser.reset_input_buffer()
        ser.write(frame)
        assert read_raw(ser, REPLY_TIMEOUT_S) == b"", frame.hex(" ")
    client.address = 5
    with pytest.raises(minimalmodbus.NoResponseError):
        client.read_registers(180, 6)
    client.address = 9
    # a frame cut short on the line, then a pause: the next request is answered
    ser.write(bytes.fromhex("09 10 01 9A"))
    time.sleep(0.25)
    assert len(client.read_registers(180, 6)) == 6
    assert emu.reads_answered >= 1 and not emu.streaming


# ----------------------------------------------------------------------------- the stream, around the reads
def test_stream_starts_and_stops_between_modbus_reads(client, emu):
    ser = client.serial
    before = client.read_registers(180, 6)
    client.write_register(410, 0x0200, functioncode=16)  # minimalmodbus checks the 8-byte echo itself
    assert emu.streaming and emu.start_requests == 1
    data = read_raw(ser, 0.3)
    ser.write(read_request(9, 180, 6))  # not answered while streaming: the line carries only frames
    data += read_raw(ser, 0.3)
    ser.write(b"\xff" * 50)
    time.sleep(0.05)
    data += read_raw(ser, 0.1)
    frames = stream_frames(data)
    assert 45 <= len(frames) <= 80  # ~0.65 s at 100 Hz
    assert all(-550 < f[2] < -400 for f in frames)
    assert not emu.streaming and emu.jams == 1
    assert read_raw(ser, 0.2) == b""  # stopped
    after = client.read_registers(180, 6)  # back in Modbus mode
    assert len(before) == len(after) == 6 and -550 < s16(after[2]) < -400
    client.write_register(410, 0x0200, functioncode=16)  # and it starts again
    assert len(stream_frames(read_raw(ser, 0.2)[:160])) == 10
    ser.write(b"\xff" * 50)
    wait_until(lambda: not emu.streaming)
    assert emu.jams == 2


# ----------------------------------------------------------------------------- the reader's identity read
FAST = fast_devices(robotiq_jam_settle_s=0.02, robotiq_echo_timeout_s=0.3, robotiq_info_timeout_s=0.1)


def test_reader_reads_the_identity_before_the_stream(hub):
    with reader_on(RobotiqSerialEmulator(hub), lambda e: RobotiqSerialReader(e.path, 19200, devices=FAST)) as (
            emu, rd):
        assert rd.device_info == {"serial_number": "EMU-0001", "production_year": 2020,
                                  "firmware_version": "FTS-3.0.2", "unavailable": {}}
        assert rd.device_info_text() == "serial number EMU-0001, production year 2020, firmware FTS-3.0.2"
        assert emu.reads_answered == 3 and emu.start_requests == 1
        emu.disconnect()  # a reconnect does not read again
        wait_until(lambda: emu.start_requests >= 2, timeout=3.0)
        assert emu.reads_answered == 3


def test_reader_without_identity_registers_still_streams(hub):
    emu = RobotiqSerialEmulator(hub, identity_registers=False)
    with reader_on(emu, lambda e: RobotiqSerialReader(e.path, 19200, devices=FAST)) as (emu, rd):
        info = rd.device_info
        assert info["serial_number"] is info["production_year"] is info["firmware_version"] is None
        assert info["unavailable"]["serial_number"] == (
            "the sensor answered the read of register 510 with Modbus exception 2, illegal data address")
        assert rd.device_info_text().startswith("serial number: unavailable (the sensor answered the read of "
                                                "register 510 with Modbus exception 2")
        assert emu.exceptions_sent == 3 and rd.wait_for_sample(1.0) is not None


def test_reader_on_a_silent_port_reports_the_identity_unavailable():
    port = PtyPort("mute-sensor")
    port.open()
    rd = RobotiqSerialReader(port.path, 19200, devices=FAST).start()
    try:
        wait_until(lambda: rd.last_error and "no echo" in rd.last_error)
        why = "no reply to a Modbus read of register 510 (slave 9) in 0.1 s (devices.robotiq_info_timeout_s)"
        assert rd.device_info["unavailable"] == dict.fromkeys(("serial_number", "production_year",
                                                               "firmware_version"), why)
        assert rd.device_info_text().startswith(f"serial number: unavailable ({why})")
    finally:
        rd.stop()
        port.close()


def test_tcp_reader_has_no_identity_to_read():
    info = RobotiqTcpReader("127.0.0.1").device_info
    assert info["serial_number"] is None
    assert "carries no identity registers" in info["unavailable"]["serial_number"]


# ----------------------------------------------------------------------------- a run reports it
def test_a_run_on_the_serial_sensor_reports_its_serial_number(tmp_path):
    pytest.importorskip("rtde_control")
    from powersteer.record import read_metadata
    from test_run_helpers import bench, make_config, session

    cfg = make_config()
    out = tmp_path / "run"
    with bench(cfg, "static", 0, wrist="robotiq-serial") as emu:
        s = session(cfg, emu, out, seconds=1.0)
        s.run()  # its exit code is not the point here: on a loaded machine the robot's watchdog may end it
    said = "wrist sensor: serial number EMU-0001, production year 2020, firmware FTS-3.0.2"
    i = next(k for k, m in enumerate(s.messages) if m.startswith("wrist sensor ok: "))
    assert s.messages[i + 1] == said, "\n".join(s.messages)
    info = {"serial_number": "EMU-0001", "production_year": 2020, "firmware_version": "FTS-3.0.2",
            "unavailable": {}}
    assert s.summary["sensors"]["wrist"]["device_info"] == info
    assert read_metadata(out / "log.mcap")["device_info"]["wrist"] == info
