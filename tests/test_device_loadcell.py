"""LoadCellReader and LoadCellHealth against LoadCellEmulator (the twin's saturated load cell on a pty)."""

from __future__ import annotations

import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from device_helpers import collect, fast_devices, hub_fixture, reader_on, wait_until
from powersteer.config import Config, DevicesConfig
from powersteer.core.types import ProbeSample
from powersteer.devices.loadcell import LoadCellHealth, LoadCellReader
from powersteer.emulators.sensors import LoadCellEmulator

pytestmark = pytest.mark.realtime  # wall-clock emulators: run one at a time (tests/conftest.py)

FAST = fast_devices(loadcell_pinned_samples=10)
D = DevicesConfig()

hub = hub_fixture(seed=4)  # twin.loadcell.mode defaults to "saturated" (the seed's cell)


@pytest.fixture
def link(hub):
    with reader_on(LoadCellEmulator(hub), lambda emu: LoadCellReader(emu.path, 9600, devices=FAST)) as pair:
        yield pair


def test_default_calibration_is_the_healthy_model_inverted():
    cfg = Config().twin.loadcell
    # compression raises the output by sensitivity * F; along the cell's z compression is negative
    lsb_v = cfg.vref_v / 2**cfg.adc_bits
    assert D.loadcell_gain_n_per_count == pytest.approx(-lsb_v / cfg.sensitivity_v_per_n)
    assert D.loadcell_offset_counts == pytest.approx(cfg.healthy_rest_v / lsb_v)


def test_round_trip_counts_to_force_on_the_cells_axis(link):
    emu, rd = link
    got = collect(rd, 0.4)
    sent = [h.values[0] for h in emu.history if h.intact]
    counts = [round(s.force_sensor[2] / D.loadcell_gain_n_per_count + D.loadcell_offset_counts) for s in got]
    assert any(sent[i : i + len(counts)] == counts for i in range(len(sent) - len(counts) + 1))
    assert len(set(counts)) > 1  # noise moves the output across a bit boundary, so the match is not trivial
    for s, c in zip(got, counts, strict=True):
        assert s.force_sensor[0] == 0.0 and s.force_sensor[1] == 0.0
        assert s.force_sensor[2] == D.loadcell_gain_n_per_count * (c - D.loadcell_offset_counts)
    # the saturated cell rests near 4.2 V = 860 counts: the healthy calibration reads ~ -17 N of "tension"
    assert all(858 <= c <= 862 for c in counts)
    assert rd.latest_counts == counts[-1]
    rate = (len(got) - 1) / (got[-1].t - got[0].t)
    assert 45.0 <= rate <= 55.0


def test_saturated_cell_is_stuck_under_compression(link, hub):
    tw = hub.twin
    emu, rd = link
    before = collect(rd, 0.3)
    preload = tw.loadcell.preload_n
    try:
        # +10 N of compression relative to the state the cell was found in (the saturated model responds to
        # compression - preload, so lowering the preload by 10 N is the same load change)
        hub.call(tw.loadcell.set_preload, preload - 10.0)
        time.sleep(0.05)
        after = collect(rd, 0.3)
    finally:
        hub.call(tw.loadcell.set_preload, preload)
    v = rd.check_response(before, after, expected_delta_n=-10.0)  # compression is -z along the cell
    assert not v.usable
    assert v.reason.startswith("loadcell unusable: stuck")
    assert abs(v.observed_delta_counts) <= 1 and v.expected_delta_counts == pytest.approx(204.8)
    assert rd.verdict is v and "stuck" in rd.last_error and emu.path in rd.last_error


def test_saturated_cell_gives_half_the_response_in_tension(link, hub):
    tw = hub.twin
    _, rd = link
    before = collect(rd, 0.3)
    preload = tw.loadcell.preload_n
    try:
        hub.call(tw.loadcell.set_preload, preload + 10.0)  # 10 N of tension: the model drops 0.5 V, not 1.0 V
        time.sleep(0.05)
        after = collect(rd, 0.3)
    finally:
        hub.call(tw.loadcell.set_preload, preload)
    v = rd.check_response(before, after, expected_delta_n=+10.0)
    assert not v.usable
    # -0.5 V = -102.4 counts (floor of the ADC: -102 or -103) against the calibrated -204.8
    assert v.observed_delta_counts in (-102.0, -103.0)
    assert "50 %" in v.reason and "loadcell_gain_n_per_count" in v.reason


def test_pinned_output_is_detected_while_running(link, hub):
    tw = hub.twin
    _, rd = link
    cfg = tw.loadcell.cfg
    old = cfg.saturated_rest_v
    try:
        hub.call(setattr, cfg, "saturated_rest_v", 6.0)  # beyond vref: the ADC reads full scale
        wait_until(lambda: rd.verdict is not None, timeout=2.0)
    finally:
        hub.call(setattr, cfg, "saturated_rest_v", old)
    assert not rd.verdict.usable and "pinned at 1023 (ADC full scale)" in rd.verdict.reason
    assert "the probe force is unusable" in rd.last_error


def test_health_check_numbers():
    h = LoadCellHealth.from_config(D)
    # a healthy cell: 10 N of compression (-10 N along z) moves 512 -> 717 counts (+204.8)
    before, after = [511, 512, 512, 513], [716, 717, 717, 718]
    v = h.check_response(before, after, -10.0)
    assert v.usable and v.observed_delta_counts == 205.0 and "responds as calibrated" in v.reason
    # the same, given as the reader's samples
    s = [ProbeSample(0.0, i, np.array([0.0, 0.0, D.loadcell_gain_n_per_count * (c - 512)])) for i, c in
         enumerate(after)]
    assert h.check_response(before, s, -10.0).usable
    # reversed wiring
    v = h.check_response(before, [307, 307], -10.0)
    assert not v.usable and "-100 %" in v.reason
    # pinned
    assert not h.check_pinned([1023] * 5).usable and not h.check_pinned([0, 0]).usable
    assert h.check_pinned([1023, 1022]).usable
    v = h.check_response([1023] * 3, [1023] * 3, -10.0)
    assert not v.usable and "pinned" in v.reason
    # too small a change to judge: 0.2 N is ~4 counts
    with pytest.raises(ValueError, match="apply at least"):
        h.check_response(before, after, -0.2)
    with pytest.raises(ValueError, match="gain"):
        LoadCellHealth(0.0, 512)


def test_nan_lines_garbage_and_truncation(link):
    emu, rd = link
    rd.poll()
    emu.set_nan(True)
    wait_until(lambda: rd.stats.nan_frames >= 3)
    emu.set_nan(False)
    s0 = rd.stats
    junk = emu.inject_garbage(5)
    assert not any(chr(b).isdigit() for b in junk)
    wait_until(lambda: rd.stats.frames_bad > s0.frames_bad)
    emu.inject_truncated()
    wait_until(lambda: rd.stats.frames_bad > s0.frames_bad + 1)
    time.sleep(0.1)
    s1 = rd.stats
    got = rd.poll()
    assert sum(np.isnan(s.force_sensor[2]) for s in got) == s1.nan_frames
    # garbage joins the next line (one bad line), the cut line joins the next (one bad line)
    assert s1.frames_bad - s0.frames_bad == 2
    assert sum(not h.intact for h in emu.history) == 1


def test_dropout_reported(link):
    emu, rd = link
    emu.mute(True)
    wait_until(lambda: rd.last_error and "no frame in 0.5 s" in rd.last_error)
    assert emu.path in rd.last_error and "Arduino" in rd.last_error
    emu.mute(False)
    wait_until(lambda: rd.age() < 0.1, timeout=2.0)
