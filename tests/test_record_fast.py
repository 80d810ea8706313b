"""The recorder's fast paths against mcap's own writer and reader: same bytes, same values."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from powersteer import record
from powersteer.config import RecordConfig
from powersteer.core.types import Command, ProbeSample, Reason, RobotState, WrenchSample
from powersteer.record import Recorder, read_log

DT = 0.002


def _write(path, n=2000, compression="zstd"):
    """The loop's topics with awkward values: tiny, huge, negative zero, non-finite, ints in floats."""
    rng = np.random.default_rng(7)
    cfg = RecordConfig(chunk_size_bytes=4096, flush_interval_s=0.1, compression=compression)  # many chunks
    with Recorder(path, {"scenario": "fast", "n": n}, config=cfg) as rec:
        for i in range(n):
            t = 3.0 + i * DT
            w = rng.normal(size=6) * 10.0 ** rng.integers(-9, 9, size=6)
            if i % 97 == 0:
                w[2] = np.nan
            if i % 5 == 0:
                rec.wrist_raw(WrenchSample(t, i // 5, w))
            if i % 10 == 0:
                rec.probe_raw(ProbeSample(t, i // 10, w[:3].astype(np.float32).astype(float)))
            rec.robot_state(RobotState(t, w * 0.1, -w, running=bool(i % 3)))
            rec.command(t, Command(list(w * 1e-3), (Reason.SPEED_CAP,) if i % 2 else (), tuple(w), w[:3],
                                   fixture_active=bool(i % 4)))
            rec.truth(t, w, w[:3], w * 2, grip=bool(i % 2), penetration_m=-0.0 if i % 2 else 1e-300,
                      segment=f"s{i % 3}")
            if i % 500 == 0:
                rec.event(t, f"event {i}")
    return n


def test_fast_append_writes_the_same_bytes_as_mcap_add_message(tmp_path, monkeypatch):
    fast = tmp_path / "fast.mcap"
    _write(fast)
    monkeypatch.setattr(record.writer._ChunkAppender, "for_writer", classmethod(lambda cls, w: None))
    public = tmp_path / "public.mcap"
    _write(public)
    assert fast.read_bytes() == public.read_bytes()


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_read_log_matches_mcaps_reader_value_for_value(tmp_path, compression):
    path = tmp_path / "log.mcap"
    n = _write(path, compression=compression)
    log = read_log(path)
    assert log.complete and log.error == "" and log.metadata == {"scenario": "fast", "n": n}
    expected: dict[str, list[dict]] = {}
    with open(path, "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages(log_time_order=False):
            expected.setdefault(ch.topic, []).append(json.loads(m.data))
            assert m.log_time == int(expected[ch.topic][-1]["t"] * 1e9)
    assert set(log) == set(expected)
    assert len(log["/robot/state"]) == n and len(log["/wrist/raw"]) == n // 5
    for topic, msgs in expected.items():
        tab = log[topic]
        for key in msgs[0]:
            col = tab[key]
            for i in (0, 1, 97, len(msgs) // 2, len(msgs) - 1):
                if i >= len(msgs):
                    continue
                want = msgs[i][key]
                got = col[i]
                if isinstance(want, list) and want and not isinstance(want[0], str):
                    want = np.array([np.nan if x is None else x for x in want], dtype=float)
                    np.testing.assert_array_equal(got, want)  # exact, NaN where null
                elif isinstance(want, list):
                    assert list(got) == want
                else:
                    assert got == want, (topic, key, i)
    # a NaN went in as null and comes out as NaN; -0.0 and 1e-300 survive exactly
    assert np.isnan(log["/robot/state"].tcp_pose[0, 2])
    pen = log["/truth"].penetration_m
    assert pen[0] == 1e-300 and pen[1] == 0.0 and np.signbit(pen[1])
    assert list(log["/control/command"].reasons[1]) == ["speed_cap"]


@pytest.mark.parametrize("frac", [0.2, 0.55, 0.75])
def test_truncated_file_reads_whole_chunks_only(tmp_path, frac):
    path = tmp_path / "log.mcap"
    _write(path)
    full = read_log(path)
    cut = tmp_path / "cut.mcap"
    blob = path.read_bytes()
    cut.write_bytes(blob[: int(len(blob) * frac)])
    log = read_log(cut)
    assert not log.complete and log.error
    k = len(log["/robot/state"])
    assert 0 < k < len(full["/robot/state"])
    np.testing.assert_array_equal(log["/robot/state"].tcp_twist, full["/robot/state"].tcp_twist[:k])
