"""RobotiqSerialReader against RobotiqSerialEmulator (Modbus RTU stream on a pseudo-terminal)."""

from __future__ import annotations

import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from device_helpers import align, collect, fast_devices, hub_fixture, intact, quiet, reader_on, values, wait_until
from powersteer.devices.robotiq import RobotiqSerialReader
from powersteer.emulators.pty import PtyPort
from powersteer.emulators.sensors import RobotiqSerialEmulator
from powersteer.protocols import robotiq as rq

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)

FAST = fast_devices(robotiq_jam_settle_s=0.02, robotiq_echo_timeout_s=0.3)

hub = hub_fixture(seed=2)


def open_reader(emu):
    return RobotiqSerialReader(emu.path, 19200, devices=FAST)


@pytest.fixture
def link(hub):
    with reader_on(RobotiqSerialEmulator(hub), open_reader) as pair:
        yield pair


def test_handshake_is_jam_then_start_stream_write_and_stop_jams(hub):
    with reader_on(RobotiqSerialEmulator(hub), open_reader) as (emu, rd):
        jam = bytes([0xFF]) * FAST.robotiq_jam_bytes
        # function-3 reads of the serial number (510, 4 registers), the production year (514, 1) and the
        # firmware version (500, 3), CRCs as the Modbus routine gives them, before the start write
        reads = bytes.fromhex("09 03 01 FE 00 04 25 4D  09 03 02 02 00 01 25 3A  09 03 01 F4 00 03 44 8D")
        start = bytes.fromhex("09 10 01 9A 00 01 02 02 00 CD CA")
        assert bytes(emu.received) == jam + reads + start
        assert emu.start_requests == 1 and emu.streaming
        rd.stop()
        wait_until(lambda: len(emu.received) >= 2 * len(jam) + len(reads) + len(start))
        assert bytes(emu.received) == jam + reads + start + jam
        assert not emu.streaming and emu.jams == 1
        # the echo before the stream was recognised, not counted as garbage
        assert rd.stats.bytes_discarded == 0 and rd.stats.frames_bad == 0


def test_round_trip_and_rate(link):
    emu, rd = link
    got = collect(rd, 1.1)
    align(values(got), intact(emu, rq.quantize_rtu))
    rate = (len(got) - 1) / (got[-1].t - got[0].t)
    assert 90.0 <= rate <= 110.0 and 90.0 <= rd.stats.rate_hz <= 110.0
    assert -5.5 < np.mean([s.wrench_sensor[2] for s in got]) < -4.0


def test_garbage_bad_crc_and_truncation_exact_counters(link):
    emu, rd = link
    s0 = rd.stats
    rd.poll()
    emu.inject_garbage(23)
    # the garbage may arrive over several reads: wait for all of it, then check nothing more is discarded
    wait_until(lambda: rd.stats.bytes_discarded - s0.bytes_discarded >= 23)
    time.sleep(0.05)
    s1 = rd.stats
    assert (s1.bytes_discarded - s0.bytes_discarded, s1.frames_bad - s0.frames_bad) == (23, 0)
    emu.inject_bad_crc()
    wait_until(lambda: rd.stats.frames_bad > s1.frames_bad)
    time.sleep(0.05)
    s2 = rd.stats
    # the bad frame fails its CRC (1 bad), its 16 bytes are discarded while rescanning for the next header
    assert (s2.frames_bad - s1.frames_bad, s2.bytes_discarded - s1.bytes_discarded) == (1, 16)
    emu.inject_truncated()
    wait_until(lambda: rd.stats.frames_bad > s2.frames_bad)
    time.sleep(0.05)
    s3 = rd.stats
    # 8 bytes of a frame + the next frame: one failed CRC window, the 8 bytes discarded, the next frame kept
    assert (s3.frames_bad - s2.frames_bad, s3.bytes_discarded - s2.bytes_discarded) == (1, 8)
    got = values(rd.poll())
    sent = intact(emu, rq.quantize_rtu)
    i = align(got, sent)
    assert sent[i : i + len(got)] == got  # only the two damaged frames were lost
    assert sum(not h.intact for h in emu.history) == 2
    assert rd.stats.reconnects == 0


def test_nan_cannot_be_sent_on_int16(link):
    emu, _ = link
    with pytest.raises(ValueError, match="no NaN"):
        emu.set_nan(True)


def test_software_zero(link, hub):
    emu, rd = link
    offset = rd.zero()
    assert offset == rd.zero_offset and offset[2] < -4.0
    got = collect(rd, 0.3)
    sent = intact(emu, rq.quantize_rtu)
    restored = [tuple(round(v + o, 3) for v, o in zip(s.wrench_sensor.tolist(), offset, strict=True))
                for s in got]
    align(restored, [tuple(round(v, 3) for v in s) for s in sent])
    rd.clear_zero()
    wait_until(lambda: rd.latest().wrench_sensor[2] < -4.0)
    with quiet(hub):
        rd.zero()
        after = np.array([s.wrench_sensor for s in collect(rd, 0.2)])
    assert len(after) >= 15 and (after == 0.0).all()  # noise-free at rest: exactly the zeroed reading
    rd.clear_zero()


def test_dropout_reports_then_restarts_the_stream(link):
    emu, rd = link
    emu.mute(True)
    t0 = time.monotonic()
    wait_until(lambda: rd.last_error and "no frame in 0.5 s" in rd.last_error)
    assert time.monotonic() - t0 < 2.0 and emu.path in rd.last_error
    assert rd.age() > 0.5
    emu.mute(False)
    wait_until(lambda: rd.age() < 0.05, timeout=2.0)
    assert emu.start_requests >= 2  # the reopened link wrote the start command again


def test_hangup_then_reopen_the_same_path(link):
    emu, rd = link
    n0 = rd.stats.samples
    emu.disconnect()
    wait_until(lambda: rd.last_error and "lost the link" in rd.last_error)
    wait_until(lambda: rd.stats.samples > n0 + 10 and rd.stats.reconnects >= 1, timeout=3.0)
    assert rd.connected


def test_unplugged_then_plugged_back(link):
    emu, rd = link
    emu.stop()
    wait_until(lambda: rd.last_error and "cannot open" in rd.last_error)
    assert emu.path in rd.last_error and "19200 baud" in rd.last_error
    n0 = rd.stats.samples
    emu.start()
    wait_until(lambda: rd.stats.samples > n0 + 10, timeout=3.0)


def test_no_echo_is_reported():
    port = PtyPort("mute-sensor")
    port.open()
    rd = RobotiqSerialReader(port.path, 19200, devices=FAST).start()
    try:
        wait_until(lambda: rd.last_error and "no echo" in rd.last_error)
        assert "slave 9, register 410 = 0x0200" in rd.last_error and port.path in rd.last_error
        assert not rd.connected and rd.running
    finally:
        rd.stop()
        port.close()


def test_bad_arguments():
    with pytest.raises(ValueError, match="slave id"):
        RobotiqSerialReader("/dev/ttyUSB0", 19200, slave_id=300)
    with pytest.raises(ValueError, match="baud"):
        RobotiqSerialReader("/dev/ttyUSB0", 0)
