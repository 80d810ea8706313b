"""The sensor emulators seen from a bare client: bytes on the wire, commands, faults, life cycle."""

from __future__ import annotations

import os
import select
import socket
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from device_helpers import hub_fixture, quiet
from powersteer.emulators.sensors import (
    LoadCellEmulator,
    RobotiqSerialEmulator,
    RobotiqTcpEmulator,
    VarienseEmulator,
)
from powersteer.protocols import loadcell as lcp
from powersteer.protocols import robotiq as rq
from powersteer.protocols import variense as vp

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)

hub = hub_fixture(seed=5)


def read_for(fd_or_sock, seconds):
    out = bytearray()
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        r, _, _ = select.select([fd_or_sock], [], [], left)
        if r:
            if isinstance(fd_or_sock, socket.socket):
                chunk = fd_or_sock.recv(65536)
            else:
                chunk = os.read(fd_or_sock, 65536)
            if not chunk:
                break
            out += chunk
    return bytes(out)


def open_raw(path):
    import tty

    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    return fd


def test_tcp_refuses_remote_hosts_and_bad_ports(hub):
    for host in ("0.0.0.0", "192.168.1.5", "example.org"):
        with pytest.raises(ValueError, match="allow_remote=True"):
            RobotiqTcpEmulator(hub, host=host, port=0)
    RobotiqTcpEmulator(hub, host="0.0.0.0", port=0, allow_remote=True)  # constructed, not started
    RobotiqTcpEmulator(hub, host="localhost", port=0)
    with pytest.raises(ValueError, match="port"):
        RobotiqTcpEmulator(hub, port=70000)


def test_tcp_stream_to_two_clients_and_set_zro(hub):
    emu = RobotiqTcpEmulator(hub, port=0, cmd_port=0).start()
    try:
        assert emu.port > 0 and emu.cmd_port > 0 and emu.port != emu.cmd_port
        a = socket.create_connection(("127.0.0.1", emu.port))
        b = socket.create_connection(("127.0.0.1", emu.port))
        data_a = read_for(a, 0.5)
        data_b = read_for(b, 0.05)
        dec = rq.AsciiStreamDecoder()
        frames = dec.feed(data_a)
        assert 40 <= len(frames) <= 60 and dec.frames_bad == 0 and dec.bytes_discarded == 0
        assert data_a.startswith(b"( ") and data_a.endswith(b" )")
        assert rq.AsciiStreamDecoder().feed(data_b)  # the second client gets the stream too
        # the tool weight at the home pose: sensor z about -4.7 N
        assert -5.5 < np.mean([f.wrench[2] for f in frames]) < -4.0
        with quiet(hub):
            with socket.create_connection(("127.0.0.1", emu.cmd_port)) as c:
                c.sendall(b"SET ZRO")
            deadline = time.monotonic() + 1.0
            while emu.zero_commands == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert emu.zero_commands == 1
            read_for(a, 0.05)
            frames = rq.AsciiStreamDecoder().feed(read_for(a, 0.2))
        assert len(frames) >= 10 and {f.wrench for f in frames} == {(0.0,) * 6}
        emu.disconnect()
        assert read_for(a, 0.3) == b""  # closed by the emulator
        a.close()
        b.close()
    finally:
        emu.close()
    # stopped: the ports are closed
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", emu.port), timeout=0.5)


def test_rtu_start_echo_stream_and_jam(hub):
    emu = RobotiqSerialEmulator(hub).start()
    fd = open_raw(emu.path)
    try:
        assert read_for(fd, 0.2) == b""  # idle until asked
        os.write(fd, rq.start_stream_request())
        data = read_for(fd, 0.5)
        echo = bytes.fromhex("09 10 01 9A 00 01") + rq.append_crc(bytes.fromhex("09 10 01 9A 00 01"))[-2:]
        assert data[:8] == echo == rq.start_stream_reply()
        body = data[8:]
        dec = rq.RtuStreamDecoder()
        frames = dec.feed(body)
        assert 40 <= len(frames) <= 60 and dec.frames_bad == 0 and dec.bytes_discarded == 0
        assert body[:2] == b"\x20\x4e" and len(body) % 16 == 0
        os.write(fd, rq.jam_signal(50))
        read_for(fd, 0.1)
        assert read_for(fd, 0.2) == b"" and not emu.streaming and emu.jams == 1
        # a write with a bad CRC is ignored
        bad = bytearray(rq.start_stream_request())
        bad[-1] ^= 0xFF
        os.write(fd, bytes(bad))
        assert read_for(fd, 0.2) == b""
        emu.inject_bad_crc()
        os.write(fd, rq.start_stream_request())
        data = read_for(fd, 0.3)
        frames = [data[8 + 16 * i : 8 + 16 * (i + 1)] for i in range((len(data) - 8) // 16)]
        assert not rq.check_crc(frames[0]) and all(rq.check_crc(f) for f in frames[1:])
    finally:
        os.close(fd)
        emu.close()
    assert not os.path.lexists(emu.path)


def test_rtu_clips_to_the_int16_range(hub):
    emu = RobotiqSerialEmulator(hub)
    assert emu._values(type("S", (), {"wrench_sensor": [500.0, -400.0, 1.0, 40.0, -40.0, 0.5]})()) == (
        327.67, -327.68, 1.0, 32.767, -32.768, 0.5)
    emu.close()


@pytest.mark.parametrize("layout, size, start", [("public", 20, b"\x0d\x14f"), ("seed", 18, b"\x00")])
def test_variense_frames_and_commands(hub, layout, size, start):
    emu = VarienseEmulator(hub, layout).start()
    fd = open_raw(emu.path)
    try:
        data = read_for(fd, 0.5)
        assert len(data) % size == 0 and 20 <= len(data) // size <= 30
        assert data.startswith(start) and data[size - 1] == 0xFF
        frames = vp.VarienseDecoder(layout).feed(data)
        ts = [f.timestamp for f in frames]
        assert all(b - a == 20 for a, b in zip(ts, ts[1:], strict=False))  # 50 Hz in milliseconds
        with quiet(hub):
            os.write(fd, b"z")
            read_for(fd, 0.1)
            frames = vp.VarienseDecoder(layout).feed(read_for(fd, 0.2))
        # zeroed: the readings are zero to rounding (the arm's drives still settle by ~1e-30 N)
        assert emu.commands == ["zero"] and len(frames) >= 5
        assert np.allclose([f.force for f in frames], 0.0, atol=1e-9)
        if layout == "public":
            os.write(fd, b"r")
            read_for(fd, 0.1)
            assert {f.kind for f in vp.VarienseDecoder().feed(read_for(fd, 0.2))} == {"r"}
    finally:
        os.close(fd)
        emu.close()
    with pytest.raises(ValueError, match="layout"):
        VarienseEmulator(hub, "auto")


def test_loadcell_lines_are_the_twins_counts(hub):
    emu = LoadCellEmulator(hub).start()
    fd = open_raw(emu.path)
    try:
        data = read_for(fd, 0.4)
        lines = data.split(b"\r\n")
        assert lines[-1] == b"" and all(ln.isdigit() for ln in lines[:-1])
        dec = lcp.LoadcellDecoder()
        counts = [f.count for f in dec.feed(data)]
        sent = [h.values[0] for h in emu.history]
        assert any(sent[i : i + len(counts)] == counts for i in range(len(sent)))
        assert all(858 <= c <= 862 for c in counts)  # the saturated cell at 4.2 V
        emu.set_nan(True)
        read_for(fd, 0.05)
        assert set(read_for(fd, 0.1).split(b"\r\n")[:-1]) == {b"nan"}
        emu.set_nan(False)
    finally:
        os.close(fd)
        emu.close()


def test_mute_freeze_and_hangup_on_a_pty(hub):
    emu = VarienseEmulator(hub).start()
    fd = open_raw(emu.path)
    try:
        emu.mute(True)
        read_for(fd, 0.05)
        assert read_for(fd, 0.2) == b""
        emu.mute(False)
        emu.freeze(True)
        read_for(fd, 0.05)
        frames = vp.VarienseDecoder().feed(read_for(fd, 0.2))
        assert len(frames) >= 5 and len({f.force for f in frames}) == 1
        emu.freeze(False)
        old = os.readlink(emu.path)
        emu.disconnect()
        with pytest.raises(OSError):
            for _ in range(3):  # the hung-up terminal: reads fail (EIO) or return end-of-file
                if os.read(fd, 100) == b"":
                    raise OSError("eof")
        assert os.path.islink(emu.path) and os.readlink(emu.path) != old  # a new terminal at the same path
        fd2 = open_raw(emu.path)
        assert vp.VarienseDecoder().feed(read_for(fd2, 0.2))
        os.close(fd2)
    finally:
        os.close(fd)
        emu.close()


def test_garbage_never_contains_a_frame_start(hub):
    for emu, banned in (
        (RobotiqTcpEmulator(hub, port=0), b"( \t\r\n"),
        (RobotiqSerialEmulator(hub), b"\x20"),
        (VarienseEmulator(hub), b"\x0d\x00"),
        (LoadCellEmulator(hub), b"0123456789\r\n"),
    ):
        junk = emu.inject_garbage(2000)
        assert len(junk) == 2000 and not set(junk) & set(banned)
        emu.close()
    with pytest.raises(ValueError, match="no CRC"):
        VarienseEmulator(hub).inject_bad_crc()
    with pytest.raises(ValueError, match="positive"):
        LoadCellEmulator(hub).inject_garbage(0)
