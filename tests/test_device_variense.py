"""VarienseReader against VarienseEmulator (public 20-byte and seed 18-byte layouts on a pseudo-terminal)."""

from __future__ import annotations

import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from device_helpers import align, collect, fast_devices, hub_fixture, intact, quiet, reader_on, values, wait_until
from powersteer.devices.errors import DeviceError
from powersteer.devices.variense import VarienseReader
from powersteer.emulators.sensors import VarienseEmulator
from powersteer.protocols import variense as vp

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)

FAST = fast_devices()

hub = hub_fixture(seed=3)


def variense_link(hub, layout="public", reader_layout="auto"):
    """An emulator sending ``layout`` frames and a reader expecting ``reader_layout`` on it (a context)."""
    return reader_on(VarienseEmulator(hub, layout),
                     lambda emu: VarienseReader(emu.path, 9600, reader_layout, devices=FAST))


@pytest.fixture
def link(hub):
    with variense_link(hub) as pair:
        yield pair


def forces(samples):
    return values(samples, "force_sensor")


def sent_forces(emu):
    return intact(emu, lambda v: tuple(vp.quantize_f32(x) for x in v))


@pytest.mark.parametrize("layout", ["public", "seed"])
def test_layout_detected_round_trip_and_50_hz(hub, layout):
    with variense_link(hub, layout) as (emu, rd):
        assert rd.layout == layout
        head = rd.first_bytes
        assert head[:1] == (b"\x0d" if layout == "public" else b"\x00")  # whole frames from the open on
        got = collect(rd, 1.1)
        align(forces(got), sent_forces(emu))
        rate = (len(got) - 1) / (got[-1].t - got[0].t)
        assert 45.0 <= rate <= 55.0 and 45.0 <= rd.stats.rate_hz <= 55.0
        # the probe's own weight hangs on the un-zeroed probe sensor (about 1.9 N at home)
        assert 1.0 < np.linalg.norm(np.mean([s.force_sensor for s in got], axis=0)) < 3.0
        assert rd.stats.frames_bad == 0 and rd.stats.bytes_discarded == 0


def test_fixed_layout_ignores_the_other(hub):
    with variense_link(hub, "public", "public") as (_, rd):
        assert rd.layout == "public" and rd.stats.samples >= 1
    with pytest.raises(ValueError, match="layout"):
        VarienseReader("/dev/ttyACM0", 9600, "big")


def test_zero_command_zeroes_the_twin_and_skips_transients(link, hub):
    emu, rd = link
    with quiet(hub):
        before = np.array([s.force_sensor for s in collect(rd, 0.2)])
        rd.zero()
        wait_until(lambda: emu.commands == ["zero"])
        assert bytes(emu.received) == b"z"
        wait_until(lambda: rd.stats.frames_skipped == FAST.variense_discard_after_command)
        after = np.array([s.force_sensor for s in collect(rd, 0.3)])
    # noise-free at rest: the probe's weight (about 1.9 N) before, exactly 0 after the sensor's own zero
    assert (before == before[0]).all() and 1.0 < np.linalg.norm(before[0]) < 3.0
    assert len(after) >= 10 and (after == 0.0).all()


def test_raw_frames_are_not_published_as_force(link):
    emu, rd = link
    rd.set_output("raw")
    wait_until(lambda: rd.latest_raw is not None and rd.stats.frames_skipped > 10)
    n = rd.stats.samples
    time.sleep(0.1)
    assert rd.stats.samples == n
    rd.set_output("force")
    wait_until(lambda: rd.stats.samples > n)
    assert emu.commands == ["raw", "force"]
    with pytest.raises(ValueError, match="force' or 'raw"):
        rd.set_output("counts")


def test_garbage_and_truncation_public(link):
    emu, rd = link
    s0 = rd.stats
    rd.poll()
    emu.inject_garbage(29)
    # the garbage may arrive over several reads: wait for all of it, then check nothing more is discarded.
    # A frame is delivered only when the bytes after it start a frame (a cut could have spliced it otherwise),
    # so the frame the garbage follows is rejected too: one bad frame, its 20 bytes discarded with the garbage
    wait_until(lambda: rd.stats.bytes_discarded - s0.bytes_discarded >= 29 + vp.PUBLIC_SIZE)
    time.sleep(0.05)
    s1 = rd.stats
    assert (s1.bytes_discarded - s0.bytes_discarded, s1.frames_bad - s0.frames_bad) == (29 + vp.PUBLIC_SIZE, 1)
    emu.inject_truncated()
    wait_until(lambda: rd.stats.frames_bad > s1.frames_bad)
    time.sleep(0.05)
    s2 = rd.stats
    assert s2.frames_bad - s1.frames_bad == 1
    assert s2.bytes_discarded - s1.bytes_discarded == vp.PUBLIC_SIZE // 2
    got = forces(rd.poll())
    sent = sent_forces(emu)
    i = align(got, sent)
    assert sent[i : i + len(got)] == got


def test_truncation_seed_layout_loses_only_that_frame(hub):
    with variense_link(hub, "seed") as (emu, rd):
        rd.poll()
        emu.inject_truncated()
        wait_until(lambda: rd.stats.frames_bad >= 1)
        time.sleep(0.1)
        got = forces(rd.poll())
        sent = sent_forces(emu)
        i = align(got, sent)
        assert sent[i : i + len(got)] == got and sum(not h.intact for h in emu.history) == 1


def test_nan_passed_through(link):
    emu, rd = link
    rd.poll()
    emu.set_nan(True)
    wait_until(lambda: rd.stats.nan_frames >= 3)
    emu.set_nan(False)
    time.sleep(0.05)
    got = rd.poll()
    assert sum(np.isnan(s.force_sensor).all() for s in got) == rd.stats.nan_frames
    assert np.isfinite(got[-1].force_sensor).all()


def test_dropout_message_and_reconnect(link):
    emu, rd = link
    emu.mute(True)
    t0 = time.monotonic()
    wait_until(lambda: rd.last_error and "no frame" in rd.last_error)
    assert time.monotonic() - t0 < 2.0
    assert rd.last_error == (
        f"variense: no frame in 0.5 s on {emu.path} (got 0 bytes); is the sensor plugged in?"
    )
    emu.mute(False)
    wait_until(lambda: rd.age() < 0.1, timeout=2.0)


def test_hangup_and_unplug(link):
    emu, rd = link
    n0 = rd.stats.samples
    emu.disconnect()
    wait_until(lambda: rd.stats.reconnects >= 1 and rd.stats.samples > n0 + 5, timeout=3.0)
    emu.stop()
    wait_until(lambda: not rd.connected and "cannot open" in (rd.last_error or ""))
    with pytest.raises(DeviceError, match="not connected"):
        rd.zero()
    n1 = rd.stats.samples
    emu.start()
    wait_until(lambda: rd.stats.samples > n1 + 5, timeout=3.0)


def test_missing_device_message():
    rd = VarienseReader("/nonexistent/ttyACM9", 9600, devices=FAST).start()
    try:
        wait_until(lambda: rd.last_error)
        assert rd.last_error.startswith("variense: cannot open /nonexistent/ttyACM9 (")
        assert rd.last_error.endswith("is the sensor plugged in?")
        assert rd.running and rd.stats.connects == 0
    finally:
        rd.stop()


def test_dropout_reported_within_2_s_with_the_default_settings(hub):
    # devices.reader_silence_timeout_s = 1.0 by default
    with reader_on(VarienseEmulator(hub), lambda emu: VarienseReader(emu.path, 9600)) as (emu, rd):
        emu.mute(True)
        t0 = time.monotonic()
        wait_until(lambda: rd.last_error and "no frame in 1.0 s" in rd.last_error, timeout=2.0)
        assert 0.9 <= time.monotonic() - t0 < 2.0 and rd.age() >= 1.0
