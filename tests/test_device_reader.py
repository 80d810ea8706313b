"""The shared reader machinery (table, poll, overwritten rows, commands) and the CLI spec parser."""

from __future__ import annotations

import time

import numpy as np
import pytest

import device_helpers
from powersteer.config import Config, DevicesConfig
from powersteer.devices.errors import DeviceError
from powersteer.devices.factory import open_probe, open_wrist
from powersteer.devices.loadcell import LoadCellReader
from powersteer.devices.robotiq import RobotiqSerialReader, RobotiqTcpReader
from powersteer.devices.variense import VarienseReader
from powersteer.emulators.pty import PtyPort
from powersteer.protocols import variense as vp


def wait_until(pred, timeout=2.0):
    return device_helpers.wait_until(pred, timeout, poll_s=0.005)


# ------------------------------------------------------------------ specs
def test_open_wrist_specs():
    cfg = Config()
    r = open_wrist("robotiq-tcp:192.168.1.10", cfg)
    assert isinstance(r, RobotiqTcpReader) and (r.host, r.port, r.cmd_port) == ("192.168.1.10", 63351, 63350)
    assert not r.running  # the caller starts it
    r = open_wrist("robotiq-tcp:ur5.local:1234", cfg)
    assert (r.host, r.port) == ("ur5.local", 1234)
    r = open_wrist("robotiq-tcp:[fe80::1]:5000", cfg)
    assert (r.host, r.port) == ("fe80::1", 5000)
    r = open_wrist("robotiq-tcp:[::1]", cfg.devices)
    assert (r.host, r.port) == ("::1", 63351)
    r = open_wrist("robotiq-serial:/dev/ttyUSB0", cfg)
    assert isinstance(r, RobotiqSerialReader) and (r.device, r.baud, r.slave_id) == ("/dev/ttyUSB0", 19200, 9)
    dev = DevicesConfig(robotiq_stream_port=4000, robotiq_serial_baud=9600)
    custom = Config().model_copy(update={"devices": dev})
    assert open_wrist("robotiq-tcp:h", custom).port == 4000
    assert open_wrist("robotiq-serial:/dev/x", custom).baud == 9600


@pytest.mark.parametrize(
    "spec, why",
    [
        ("robotiq", "unknown sensor 'robotiq'"),
        ("ati:/dev/x", "unknown sensor 'ati'"),
        ("robotiq-tcp:", "host is missing"),
        ("robotiq-tcp::63351", "host is missing"),
        ("robotiq-tcp:h:99999", "port '99999'"),
        ("robotiq-tcp:h:", "port ''"),
        ("robotiq-tcp:fe80::1", "in brackets"),
        ("robotiq-tcp:[fe80::1", "closing ']'"),
        ("robotiq-serial:", "serial device is missing"),
    ],
)
def test_bad_wrist_specs_list_the_accepted_forms(spec, why):
    with pytest.raises(ValueError) as ei:
        open_wrist(spec, Config())
    msg = str(ei.value)
    assert why in msg and repr(spec) in msg
    assert "robotiq-tcp:HOST[:PORT]" in msg and "robotiq-serial:DEV" in msg


def test_open_probe_specs():
    cfg = Config()
    r = open_probe("variense:/dev/ttyACM3", cfg)
    assert isinstance(r, VarienseReader)
    assert (r.device, r.baud, r.requested_layout) == ("/dev/ttyACM3", 9600, "auto")
    assert open_probe("variense", cfg).device == "/dev/ttyACM0"
    r = open_probe("loadcell:/dev/ttyACM1", cfg)
    assert isinstance(r, LoadCellReader) and r.gain_n_per_count == cfg.devices.loadcell_gain_n_per_count
    assert open_probe("none", cfg) is None
    for bad in ("honeywell:/dev/x", "variense:", "loadcell", ""):
        with pytest.raises(ValueError, match="variense:DEV") as ei:
            open_probe(bad, cfg)
        assert "loadcell:DEV" in str(ei.value) and "none" in str(ei.value)
    with pytest.raises(ValueError, match="Config"):
        open_probe("none", object())


# ------------------------------------------------------------------ reader machinery on a hand-driven pty
@pytest.fixture
def pty():
    p = PtyPort("fse103")
    p.open()
    yield p
    p.close()


FAST = DevicesConfig(reader_silence_timeout_s=0.3, reader_backoff_initial_s=0.02, reader_backoff_max_s=0.1,
                     reader_table_capacity=8, variense_discard_after_command=2)


def frame(i):
    return vp.encode_frame((float(i), -float(i), 0.5), i)


def test_poll_counts_overwritten_rows_and_stamps_arrival(pty):
    rd = VarienseReader(pty.path, 9600, "public", devices=FAST).start()
    try:
        wait_until(lambda: rd.connected)
        time.sleep(0.05)
        t0 = time.monotonic()
        # the decoder delivers a frame once the next one starts (a cut could have spliced it otherwise): the 21st
        # frame releases the 20th
        pty.write(b"".join(frame(i) for i in range(1, 22)))
        wait_until(lambda: rd.stats.samples == 20)
        t1 = time.monotonic()
        got = rd.poll()
        # capacity 8: the 12 oldest rows were overwritten before this poll
        assert [s.seq for s in got] == list(range(13, 21)) and rd.stats.overwritten == 12
        assert [s.force_sensor[0] for s in got] == [float(i) for i in range(13, 21)]
        assert all(t0 <= s.t <= t1 for s in got)
        assert rd.poll() == []
        pty.write(frame(22))
        wait_until(lambda: rd.stats.samples == 21)
        (s,) = rd.poll()
        assert s.seq == 21 and s.force_sensor.tolist() == [21.0, -21.0, 0.5]
        assert rd.latest() is s and rd.age() < 0.5
        assert rd.first_bytes[:2] == b"\x0d\x14"
    finally:
        rd.stop()


def test_commands_go_through_the_reader_thread_and_skip_transients(pty):
    rd = VarienseReader(pty.path, 9600, "public", devices=FAST).start()
    try:
        wait_until(lambda: rd.connected)
        rd.zero()
        assert pty.read(0.5) == b"z"
        pty.write(b"".join(frame(i) for i in range(1, 7)))  # the 6th releases the 5th
        wait_until(lambda: rd.stats.frames_ok == 5)
        assert rd.stats.frames_skipped == 2 and [s.force_sensor[0] for s in rd.poll()] == [3.0, 4.0, 5.0]
    finally:
        rd.stop()
    with pytest.raises(DeviceError, match="not running"):
        rd.zero()


def test_silence_on_an_open_port_names_the_bytes_received(pty):
    rd = VarienseReader(pty.path, 9600, "public", devices=FAST).start()
    try:
        wait_until(lambda: rd.connected)
        time.sleep(0.05)
        pty.write(b"\x01\x02\x03")  # bytes, but never a frame
        wait_until(lambda: rd.last_error)
        assert rd.last_error == (
            f"variense: no frame in 0.3 s on {pty.path} (got 3 bytes); is the sensor plugged in?"
        )
        assert rd.stats.bytes_discarded == 3
        wait_until(lambda: rd.stats.connects >= 2)  # it reopened the port
    finally:
        rd.stop()


def test_a_frame_with_nan_is_delivered():
    p = PtyPort("nan")
    p.open()
    rd = VarienseReader(p.path, 9600, "public", devices=FAST).start()
    try:
        wait_until(lambda: rd.connected)
        time.sleep(0.05)
        p.write(vp.encode_frame((float("nan"), 1.0, 2.0), 7, allow_nan=True) + vp.encode_frame((0.0, 1.0, 2.0), 8))
        s = rd.wait_for_sample(1.0)
        assert np.isnan(s.force_sensor[0]) and s.force_sensor[1:].tolist() == [1.0, 2.0]
        assert rd.stats.nan_frames == 1 and "NaN" in rd.last_error
    finally:
        rd.stop()
        p.close()


def test_stop_is_prompt_and_idempotent(pty):
    rd = VarienseReader(pty.path, 9600, devices=FAST).start()
    assert rd.start() is rd
    wait_until(lambda: rd.connected)
    t0 = time.monotonic()
    rd.stop()
    rd.stop()
    assert time.monotonic() - t0 < 0.5 and not rd.running and not rd.connected


def test_the_reader_module_does_not_import_its_subclasses():
    """The factories live in devices/factory.py; devices.reader imports none of its subclasses and no longer
    offers the factories' names."""
    import subprocess
    import sys

    code = ("import sys, powersteer.devices.reader as r\n"
            "subs = ('robotiq', 'variense', 'loadcell', 'factory')\n"
            "print(sorted(m for m in subs if 'powersteer.devices.' + m in sys.modules))\n"
            "print(hasattr(r, 'open_wrist'), hasattr(r, 'PROBE_SPECS'))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True).stdout
    assert out.split("\n")[:2] == ["[]", "False False"]
