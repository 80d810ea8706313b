"""The MCAP recorder: exact round trip, crash-truncated files, plain-mcap readability, cost."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from powersteer.config import RecordConfig
from powersteer.core.types import Command, ProbeSample, Reason, RobotState, WrenchSample
from powersteer.record import (
    TOPIC_COMMAND,
    TOPIC_EVENTS,
    TOPIC_PROBE_RAW,
    TOPIC_ROBOT_STATE,
    TOPIC_TRUTH,
    TOPIC_WRIST_RAW,
    Recorder,
    iter_messages,
    read_log,
)

N = 10_000
DT = 0.002


def _write_three_topics(path, n=N, config=None):
    rng = np.random.default_rng(1)
    t = 100.0 + np.arange(n) * DT
    wrench = rng.normal(size=(n, 6)) * 3.0
    pose = rng.normal(size=(n, 6))
    gain = rng.normal(size=n)
    with Recorder(path, {"scenario": "roundtrip", "rate_hz": 500.0}, config=config) as rec:
        for i in range(n):
            rec.write("/a", t[i], {"wrench_sensor": wrench[i], "seq": i})
            rec.write("/b", t[i], {"tcp_pose": pose[i].tolist(), "running": bool(i % 2)})
            rec.write("/c", t[i], {"gain": float(gain[i]), "label": f"m{i}"})
    return t, wrench, pose, gain


@pytest.fixture(scope="module")
def log_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "three.mcap"
    data = _write_three_topics(path)
    return path, data


def test_round_trip_is_exact(log_file):
    path, (t, wrench, pose, gain) = log_file
    log = read_log(path)
    assert log.complete and log.error == ""
    assert log.metadata == {"scenario": "roundtrip", "rate_hz": 500.0}
    assert set(log) == {"/a", "/b", "/c"}
    a, b, c = log["/a"], log["/b"], log["/c"]
    assert len(a) == len(b) == len(c) == N
    np.testing.assert_allclose(a.t, t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a["wrench_sensor"], wrench, rtol=0, atol=1e-12)
    assert a["wrench_sensor"].shape == (N, 6)
    assert a.seq.dtype == np.int64 and np.array_equal(a.seq, np.arange(N))
    np.testing.assert_allclose(b.tcp_pose, pose, rtol=0, atol=1e-12)
    assert b.running.dtype == bool and np.array_equal(b.running, np.arange(N) % 2 == 1)
    np.testing.assert_allclose(c.gain, gain, rtol=0, atol=1e-12)
    assert c.label[0] == "m0" and c.label[-1] == f"m{N - 1}"


def test_plain_mcap_reader_opens_it_with_json_schemas(log_file):
    path, (t, wrench, _pose, _gain) = log_file
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 3 * N
        counts = {
            ch.topic: summary.statistics.channel_message_counts[cid] for cid, ch in summary.channels.items()
        }
        assert counts == {"/a": N, "/b": N, "/c": N}
        for ch in summary.channels.values():
            assert ch.message_encoding == "json"
            sch = summary.schemas[ch.schema_id]
            assert sch.encoding == "jsonschema"
            js = json.loads(sch.data)
            assert js["type"] == "object" and "t" in js["properties"]
        a_schema = json.loads(
            summary.schemas[[c for c in summary.channels.values() if c.topic == "/a"][0].schema_id].data
        )
        assert a_schema["properties"]["wrench_sensor"]["items"] == {"type": "number"}
        assert a_schema["properties"]["wrench_sensor"]["maxItems"] == 6
        assert a_schema["properties"]["seq"] == {"type": "integer"}
        msgs = [(ch.topic, m) for _s, ch, m in reader.iter_messages(topics=["/a"])]
    assert len(msgs) == N
    first = json.loads(msgs[0][1].data)
    assert first["wrench_sensor"] == pytest.approx(list(wrench[0]), abs=1e-12)
    assert msgs[0][1].log_time == int(round(t[0] * 1e9))


def test_truncated_copies_read_a_prefix(log_file, tmp_path):
    """Cut the file anywhere: the reader returns a prefix of every topic, never raises, and loses at most
    the data since the last flush (flush_interval_s of log time plus one chunk)."""
    path, (t, wrench, _pose, gain) = log_file
    blob = path.read_bytes()
    cfg = RecordConfig()
    total_s = N * DT
    for frac in (0.0001, 0.003, 0.1, 0.37, 0.5, 0.731, 0.9, 0.999):
        cut = max(1, int(len(blob) * frac))
        p = tmp_path / f"cut_{cut}.mcap"
        p.write_bytes(blob[:cut])
        log = read_log(p)
        assert not log.complete
        n_a = len(log.get("/a", ())) if "/a" in log else 0
        if n_a:
            a = log["/a"]
            np.testing.assert_allclose(a["wrench_sensor"], wrench[:n_a], rtol=0, atol=1e-12)
            np.testing.assert_allclose(a.t, t[:n_a], rtol=0, atol=1e-12)
        if "/c" in log and len(log["/c"]):
            np.testing.assert_allclose(log["/c"].gain, gain[: len(log["/c"])], rtol=0, atol=1e-12)
        # what is lost is bounded: the bytes after the cut plus at most one flush interval / one chunk
        t_cut = frac * total_s  # log time roughly at the cut (constant message rate)
        t_read = n_a * DT
        bytes_per_s = len(blob) / total_s
        chunk_s = cfg.chunk_size_bytes / bytes_per_s * 8  # compressed chunk ~ up to 8x smaller
        assert t_read >= t_cut - cfg.flush_interval_s - chunk_s - 0.05, (frac, t_read, t_cut)
    # the very short cut (magic only / header) is an empty but valid result
    p = tmp_path / "cut_8.mcap"
    p.write_bytes(blob[:8])
    assert read_log(p) == {}


def test_flush_interval_bounds_the_loss_when_killed(tmp_path):
    """Without close(), the file already holds everything up to the last flush (in log time)."""
    path = tmp_path / "killed.mcap"
    cfg = RecordConfig(flush_interval_s=0.5, chunk_size_bytes=1 << 20)  # big chunks: only the timer flushes
    rec = Recorder(path, {}, config=cfg)
    for i in range(2000):  # 4 s of log time
        rec.write("/a", i * DT, {"x": float(i)})
    # simulate SIGKILL: copy the bytes the OS has now, never close
    blob = path.read_bytes()
    (tmp_path / "copy.mcap").write_bytes(blob)
    log = read_log(tmp_path / "copy.mcap")
    assert not log.complete
    x = log["/a"].x
    np.testing.assert_array_equal(x, np.arange(len(x)))
    assert len(x) * DT >= 4.0 - 0.5 - DT
    rec.close()


def test_loop_topic_helpers_write_the_documented_schema(tmp_path):
    path = tmp_path / "loop.mcap"
    w = np.array([1.0, -2.0, 3.0, 0.1, 0.2, 0.3])
    with Recorder(path, {"world": "twin"}) as rec:
        for i in range(5):
            t = 1.0 + i * DT
            rec.wrist_raw(WrenchSample(t, i, w + i))
            rec.probe_raw(ProbeSample(t, i, w[:3] * i))
            rec.robot_state(RobotState(t, w * 0.1, w * 0.01, running=True))
            rec.command(
                t,
                Command(
                    w * 0.001,
                    (Reason.SPEED_CAP, Reason.FIXTURE) if i else (),
                    w * 2,
                    w[:3] * 3,
                    fixture_active=bool(i),
                ),
            )
            rec.truth(t, w, w[:3], w * 0.1, operator_force_base=w[:3] * 5)
        rec.event(1.5, "armed")
    log = read_log(path)
    assert set(log) == {
        TOPIC_WRIST_RAW,
        TOPIC_PROBE_RAW,
        TOPIC_ROBOT_STATE,
        TOPIC_COMMAND,
        TOPIC_TRUTH,
        TOPIC_EVENTS,
    }
    np.testing.assert_array_equal(log[TOPIC_WRIST_RAW].wrench_sensor[3], w + 3)
    np.testing.assert_array_equal(log[TOPIC_PROBE_RAW].force_sensor[2], w[:3] * 2)
    np.testing.assert_array_equal(log[TOPIC_ROBOT_STATE].tcp_twist[0], w * 0.01)
    cmd = log[TOPIC_COMMAND]
    assert list(cmd.reasons[0]) == [] and list(cmd.reasons[1]) == ["speed_cap", "fixture"]
    np.testing.assert_array_equal(cmd.fixture_active, [False, True, True, True, True])
    np.testing.assert_array_equal(cmd.hand_wrench_base[4], w * 2)
    np.testing.assert_array_equal(log[TOPIC_TRUTH].operator_force_base[0], w[:3] * 5)
    assert log[TOPIC_EVENTS].text[0] == "armed"
    assert [m[0] for m in iter_messages(path)][:2] == [TOPIC_WRIST_RAW, TOPIC_PROBE_RAW]


def test_non_finite_values_are_strict_json_null_and_read_back_as_nan(tmp_path):
    path = tmp_path / "nan.mcap"
    with Recorder(path, {}) as rec:
        rec.write("/a", 0.0, {"v": np.array([1.0, np.nan, 2.0]), "s": 1.0})
        rec.write("/a", 0.1, {"v": np.array([1.0, 2.0, 3.0]), "s": float("inf")})
    with open(path, "rb") as f:
        raw = [m.data for _s, _c, m in make_reader(f).iter_messages()]
    assert b"NaN" not in raw[0] and b"Infinity" not in raw[1]
    json.loads(raw[0], parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))
    log = read_log(path)
    v = log["/a"].v
    assert np.isnan(v[0, 1]) and v[0, 2] == 2.0 and v[1, 2] == 3.0
    assert log["/a"].s[0] == 1.0 and np.isnan(log["/a"].s[1])


def test_bad_input_errors_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        Recorder(tmp_path / "no" / "such" / "dir.mcap", {})
    with Recorder(tmp_path / "e.mcap", {}) as rec:
        with pytest.raises(ValueError, match="must be finite"):
            rec.write("/a", float("nan"), {"x": 1.0})
        with pytest.raises(ValueError, match="type dict"):
            rec.write("/a", 0.0, {"x": {"nested": 1}})
        rec.write("/a", 0.0, {"x": 1.0})
        with pytest.raises(ValueError, match="one schema"):
            rec.write("/a", 0.1, {"y": 1.0})
    with pytest.raises(ValueError, match="closed"):
        rec.write("/a", 0.2, {"x": 1.0})
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(ValueError, match="not an MCAP file"):
        read_log(bad)
    with pytest.raises(ValueError, match="no such file"):
        read_log(tmp_path / "missing.mcap")


def test_each_command_names_the_newest_samples_it_was_given(tmp_path):
    """/control/command's wrist_seq / probe_seq are the seq of the newest raw sample logged at or before the cycle
    (a sample is logged in the cycle that polls it), -1 before the first."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from powersteer.config import load_config
    from powersteer.sim import run_sim

    cfg = load_config(overrides=["bias.samples=50"])
    run_sim(cfg, "static", seconds=1.0, out_dir=tmp_path, plots=False, snapshot=False)
    log = read_log(tmp_path / "log.mcap")
    cmd = log["/control/command"]
    tc = np.asarray(cmd.t)
    for topic, field in (("/wrist/raw", "wrist_seq"), ("/probe/raw", "probe_seq")):
        raw = log[topic]
        ts, seq = np.asarray(raw.t), np.asarray(raw["seq"])
        got = np.asarray(cmd[field])
        # the newest sample stamped at or before the cycle (the two clocks are sums of steps: 1 ns tolerance)
        i = np.searchsorted(ts, tc + 1e-9, side="right") - 1
        want = np.where(i >= 0, seq[np.maximum(i, 0)], -1)
        assert len(np.unique(got)) > 10
        # the loop's first cycle runs before any sample: -1
        assert got[0] == -1 and np.array_equal(got[got >= 0], want[got >= 0])
