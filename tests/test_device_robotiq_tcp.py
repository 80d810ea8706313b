"""RobotiqTcpReader against RobotiqTcpEmulator (the twin behind the URCap's ASCII stream on loopback)."""

from __future__ import annotations

import math
import os
import socket
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from device_helpers import align, collect, fast_devices, hub_fixture, intact, quiet, reader_on, values, wait_until
from powersteer.config import Config
from powersteer.devices.errors import DeviceError
from powersteer.devices.robotiq import RobotiqTcpReader
from powersteer.emulators.sensors import RobotiqTcpEmulator
from powersteer.protocols import robotiq as rq

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)

FAST = fast_devices()

hub = hub_fixture(seed=1)


@pytest.fixture
def link(hub):
    with reader_on(RobotiqTcpEmulator(hub, port=0, cmd_port=0),
                   lambda emu: RobotiqTcpReader("127.0.0.1", emu.port, emu.cmd_port, devices=FAST)) as pair:
        yield pair


def test_round_trip_values_equal_the_quantised_twin_samples(link):
    emu, rd = link
    got = values(collect(rd, 0.4))
    sent = intact(emu, rq.quantize_ascii)
    assert len(got) >= 30
    align(got, sent)
    # the tool weight hangs on the un-zeroed sensor: about -4.7 N along the sensor's z at the home pose
    assert -5.5 < np.mean([g[2] for g in got]) < -4.0
    st = rd.stats
    assert (st.frames_bad, st.bytes_discarded, st.nan_frames) == (0, 0, 0)


def test_rate_is_the_twins_100_hz(link):
    emu, rd = link
    got = collect(rd, 1.1)
    span = got[-1].t - got[0].t
    rate_from_stamps = (len(got) - 1) / span
    assert 90.0 <= rate_from_stamps <= 110.0
    assert 90.0 <= rd.stats.rate_hz <= 110.0
    assert all(b.seq == a.seq + 1 for a, b in zip(got, got[1:], strict=False))
    assert all(b.t >= a.t for a, b in zip(got, got[1:], strict=False))


def test_garbage_and_truncation_lose_only_the_bad_frame(link):
    emu, rd = link
    before = rd.stats
    rd.poll()
    junk = emu.inject_garbage(37)
    # the garbage may arrive over several reads: wait for all of it, then check nothing more is discarded
    wait_until(lambda: rd.stats.bytes_discarded - before.bytes_discarded >= 37)
    time.sleep(0.05)
    mid = rd.stats
    assert mid.bytes_discarded - before.bytes_discarded == 37 and mid.frames_bad == before.frames_bad
    assert b"(" not in junk
    emu.inject_truncated()
    wait_until(lambda: rd.stats.frames_bad > mid.frames_bad)
    time.sleep(0.1)
    after = rd.stats
    cut = [h for h in emu.history if not h.intact]
    assert len(cut) == 1
    cut_len = len(rq.encode_ascii_frame(cut[0].values)) // 2
    assert after.frames_bad - mid.frames_bad == 1
    assert after.bytes_discarded - mid.bytes_discarded == cut_len
    # every intact frame after the faults reached the reader, in order
    got = values(rd.poll())
    sent = intact(emu, rq.quantize_ascii)
    i = align(got, sent)
    assert sent[i : i + len(got)] == got
    assert rd.connected and rd.stats.reconnects == 0


def test_nan_is_passed_through_and_counted(link):
    emu, rd = link
    rd.poll()
    emu.set_nan(True)
    wait_until(lambda: rd.stats.nan_frames >= 5)
    emu.set_nan(False)
    time.sleep(0.1)
    got = rd.poll()
    nan = [s for s in got if np.isnan(s.wrench_sensor).all()]
    assert len(nan) == rd.stats.nan_frames >= 5
    assert "NaN" in rd.last_error and f"127.0.0.1:{emu.port}" in rd.last_error
    assert np.isfinite(got[-1].wrench_sensor).all()
    assert rd.stats.frames_bad == 0


def test_freeze_repeats_the_last_value(link):
    emu, rd = link
    emu.freeze(True)
    time.sleep(0.05)
    got = values(collect(rd, 0.2))
    emu.freeze(False)
    assert len(got) >= 15 and len(set(got)) == 1


def test_set_zro_zeroes_the_twins_wrist_sensor(link, hub):
    emu, rd = link
    with quiet(hub):
        before = np.array([s.wrench_sensor for s in collect(rd, 0.2)])
        rd.zero()
        wait_until(lambda: emu.zero_commands == 1)
        assert emu.commands == [rq.SET_ZERO_COMMAND]
        time.sleep(0.05)  # samples already in flight (the twin's latency) still carry the old offset
        after = np.array([s.wrench_sensor for s in collect(rd, 0.2)])
    # noise-free and at rest: a constant reading (the tool's weight, -4.71 N along z) before, exactly 0 after
    assert len(before) >= 15 and (before == before[0]).all() and -5.0 < before[0][2] < -4.5
    assert len(after) >= 15 and (after == 0.0).all()


def test_dropout_ages_latest_and_reports_within_2_s(link):
    emu, rd = link
    emu.mute(True)
    t0 = time.monotonic()
    wait_until(lambda: rd.last_error and "no frame in" in rd.last_error, timeout=2.0)
    assert time.monotonic() - t0 < 2.0
    assert f"127.0.0.1:{emu.port}" in rd.last_error and "URCap" in rd.last_error
    assert rd.age() > FAST.reader_silence_timeout_s
    emu.mute(False)
    wait_until(lambda: rd.age() < 0.05, timeout=2.0)
    assert rd.stats.reconnects >= 1  # the silent link was dropped and reopened


def test_disconnect_then_reconnect(link):
    emu, rd = link
    n0 = rd.stats.samples
    emu.disconnect()
    wait_until(lambda: rd.last_error and "closed" in rd.last_error, timeout=2.0)
    wait_until(lambda: rd.stats.reconnects >= 1 and rd.stats.samples > n0 + 10, timeout=3.0)
    assert rd.connected and emu.clients == 1


def test_reconnects_to_a_server_restarted_on_the_same_port(hub):
    emu = RobotiqTcpEmulator(hub, port=0, cmd_port=0).start()
    port, cmd = emu.port, emu.cmd_port
    rd = RobotiqTcpReader("127.0.0.1", port, cmd, devices=FAST).start()
    try:
        rd.wait_for_sample(2.0)
        emu.close()
        wait_until(lambda: rd.last_error and "cannot open" in rd.last_error, timeout=2.0)
        assert f"127.0.0.1:{port}" in rd.last_error
        with pytest.raises(DeviceError, match="SET ZRO"):
            rd.zero(timeout_s=0.5)
        n0 = rd.stats.samples
        emu = RobotiqTcpEmulator(hub, port=port, cmd_port=cmd).start()
        wait_until(lambda: rd.stats.samples > n0 + 10, timeout=3.0)
        assert rd.connected and rd.running
    finally:
        rd.stop()
        emu.close()


def test_connection_refused_is_reported_and_retried():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    rd = RobotiqTcpReader("127.0.0.1", port, devices=FAST).start()
    try:
        wait_until(lambda: rd.stats.errors >= 3, timeout=2.0)
        assert rd.running and not rd.connected and rd.latest() is None and math.isinf(rd.age())
        assert rd.last_error.startswith(f"robotiq-tcp: cannot open 127.0.0.1:{port}")
        with pytest.raises(DeviceError, match="no sample within"):
            rd.wait_for_sample(0.05)
    finally:
        t0 = time.monotonic()
        rd.stop()
        assert time.monotonic() - t0 < 1.0


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="port"):
        RobotiqTcpReader("127.0.0.1", 70000)
    with pytest.raises(ValueError, match="host"):
        RobotiqTcpReader("")
    with pytest.raises(ValueError, match="DevicesParams"):
        RobotiqTcpReader("127.0.0.1", devices=Config())
