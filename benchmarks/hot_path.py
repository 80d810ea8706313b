"""Per-call cost of the small hot-path pieces, each beside a plain reference measured in the same run.

The 500 Hz loop has 2000 µs per cycle; these pieces are called once or a few times per cycle.

* ``rotvec_to_matrix`` (``core.frames``, closed-form Rodrigues) beside ``scipy``'s
  ``Rotation.from_rotvec(r).as_matrix()``; target: no slower than the reference (``speedup >= 1``).
* ``transport_wrench`` (``core.frames``) beside the textbook numpy form ``R @ f``, ``R @ τ + p × (R @ f)``
  (``np.cross``); target ``speedup >= 1``.
* ``GravityModel.compensate`` (``core.gravity``, the default config's model, zeroed at home) beside the
  textbook form computed per call: the weight ``f = -m g R[2]`` and its moment ``c × f`` (``np.cross``) at
  this pose minus those at home; target ``speedup >= 1``.
* ``StateTable.write`` / ``latest`` / ``read_since`` (one new row) (``devices.statetable``) beside a
  ``collections.deque(maxlen=256)`` behind a ``threading.Lock`` (append; last element; last element);
  target: within 10x of the reference (``speedup >= 0.1``: the table also stamps sequence numbers, copies
  rows out and counts the rows a slow reader lost).
* ``Recorder.write`` (``record``, a 6-vector wrench sample) beside ``mcap``'s own ``Writer.add_message`` of
  ``json.dumps`` of the same message; target: within 2x of the reference (``speedup >= 0.5``).

Each figure is the best of ``--repeat`` timed batches of ``--calls`` calls (``timeit``), in µs per call;
``speedup`` is reference / ours (> 1: ours is faster), ``meets_target`` compares it with ``target_speedup``,
``period_fraction`` is ours / 2000 µs (every piece is far below 1 %).

Run: python benchmarks/hot_path.py [--calls N] [--repeat N] [--json]
"""

from __future__ import annotations

import argparse
import collections
import json
import tempfile
import threading
import timeit
from pathlib import Path

import numpy as np
from mcap.writer import Writer
from scipy.spatial.transform import Rotation

from powersteer.config import Config
from powersteer.core import frames as fr
from powersteer.core import gravity as gr
from powersteer.devices.statetable import StateTable
from powersteer.record import TOPIC_WRIST_RAW, Recorder

CONTROL_PERIOD_US = 2000.0  # 500 Hz control (config: loop.control_rate_hz's default)


def _per_call_us(fn, calls: int, repeat: int) -> float:
    return min(timeit.repeat(fn, number=calls, repeat=repeat)) / calls * 1e6


def _row(ours_us: float, ref_us: float, target_speedup: float) -> dict[str, float | bool]:
    return {
        "us": round(ours_us, 3),
        "reference_us": round(ref_us, 3),
        "speedup": round(ref_us / ours_us, 3),
        "target_speedup": target_speedup,
        "meets_target": ref_us / ours_us >= target_speedup,
        "period_fraction": round(ours_us / CONTROL_PERIOD_US, 5),
    }


def bench_frames(calls: int, repeat: int) -> dict[str, dict[str, float | bool]]:
    r = np.array([0.1, -2.9, 0.3])
    w = np.arange(6.0)
    R = fr.rotvec_to_matrix(r)
    p = np.array([0.01, -0.02, 0.15])

    def ref_transport() -> np.ndarray:
        f = R @ w[:3]
        return np.concatenate([f, R @ w[3:] + np.cross(p, f)])

    np.testing.assert_allclose(fr.transport_wrench(R, p, w), ref_transport(), atol=1e-12)
    np.testing.assert_allclose(fr.rotvec_to_matrix(r), Rotation.from_rotvec(r).as_matrix(), atol=1e-12)
    return {
        "rotvec_to_matrix": _row(_per_call_us(lambda: fr.rotvec_to_matrix(r), calls, repeat),
                                 _per_call_us(lambda: Rotation.from_rotvec(r).as_matrix(), calls, repeat), 1.0),
        "transport_wrench": _row(_per_call_us(lambda: fr.transport_wrench(R, p, w), calls, repeat),
                                 _per_call_us(ref_transport, calls, repeat), 1.0),
    }


def bench_gravity(calls: int, repeat: int) -> dict[str, dict[str, float | bool]]:
    cfg = Config().gravity
    R_home = fr.PRESETS["robotiq"]
    model = gr.from_config(cfg, R_home)
    R = Rotation.random(random_state=1).as_matrix()
    w = np.linspace(-3, 3, 6)
    mg, c = cfg.mass_kg * cfg.g_mps2, np.asarray(cfg.com_m, dtype=float)
    bias = np.concatenate([cfg.force_bias_n, cfg.torque_bias_nm])

    def load(Rs: np.ndarray) -> np.ndarray:  # the tool's weight in the sensor frame and its moment c × f
        f = -mg * Rs[2]
        return np.concatenate([f, np.cross(c, f)])

    def ref() -> np.ndarray:
        return w - (load(R) - (load(R_home) if cfg.zeroed_at_home else 0.0) + bias)

    np.testing.assert_allclose(model.compensate(w, R), ref(), atol=1e-12)
    return {"gravity_compensate": _row(_per_call_us(lambda: model.compensate(w, R), calls, repeat),
                                       _per_call_us(ref, calls, repeat), 1.0)}


def bench_statetable(calls: int, repeat: int) -> dict[str, dict[str, float | bool]]:
    table = StateTable(256)
    ring: collections.deque[int] = collections.deque(maxlen=256)
    lock = threading.Lock()
    for i in range(300):
        table.write(i)
        ring.append(i)

    def ref_write() -> None:
        with lock:
            ring.append(1)

    def ref_last() -> int:
        with lock:
            return ring[-1]

    write_us = _per_call_us(lambda: table.write(1), calls, repeat)
    ref_write_us = _per_call_us(ref_write, calls, repeat)
    latest_us = _per_call_us(table.latest, calls, repeat)
    ref_last_us = _per_call_us(ref_last, calls, repeat)
    seq = table.seq
    since_us = _per_call_us(lambda: table.read_since(seq - 1), calls, repeat)
    return {
        "statetable_write": _row(write_us, ref_write_us, 0.1),
        "statetable_latest": _row(latest_us, ref_last_us, 0.1),
        "statetable_read_since_1": _row(since_us, ref_last_us, 0.1),
    }


def bench_recorder(calls: int, repeat: int) -> dict[str, dict[str, float | bool]]:
    w = np.random.default_rng(0).normal(size=6)
    with tempfile.TemporaryDirectory() as tmp:
        with Recorder(Path(tmp) / "ours.mcap", {}) as rec:
            rec.write(TOPIC_WRIST_RAW, 0.0, {"wrench_sensor": w, "seq": 0})
            k = [0]

            def ours() -> None:
                k[0] += 1
                rec.write(TOPIC_WRIST_RAW, k[0] * 0.002, {"wrench_sensor": w, "seq": k[0]})

            ours_us = _per_call_us(ours, calls, repeat)
        with open(Path(tmp) / "ref.mcap", "wb") as fh:
            writer = Writer(fh)
            writer.start("", "reference")
            sid = writer.register_schema("wrist.raw", "jsonschema", b"{}")
            cid = writer.register_channel(TOPIC_WRIST_RAW, "json", sid)
            j = [0]

            def ref() -> None:
                j[0] += 1
                ns = j[0] * 2_000_000
                data = json.dumps({"wrench_sensor": w.tolist(), "seq": j[0], "t": ns * 1e-9}).encode()
                writer.add_message(cid, ns, data, ns, j[0])

            ref_us = _per_call_us(ref, calls, repeat)
            writer.finish()
    return {"recorder_write": _row(ours_us, ref_us, 0.5)}


def main() -> None:
    ap = argparse.ArgumentParser(description="per-call cost of the hot-path pieces beside plain references")
    ap.add_argument("--calls", type=int, default=5000, help="calls per timed batch")
    ap.add_argument("--repeat", type=int, default=5, help="timed batches per figure (the best is kept)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()
    res: dict[str, dict[str, float | bool]] = {}
    for part in (bench_frames, bench_gravity, bench_statetable, bench_recorder):
        res.update(part(args.calls, args.repeat))
    if args.json:
        print(json.dumps(res))
        return
    print(f"{'piece':24s} {'µs':>8s} {'reference µs':>13s} {'speedup':>8s} {'of 2 ms':>8s}")
    for name, r in res.items():
        print(f"{name:24s} {r['us']:8.2f} {r['reference_us']:13.2f} {r['speedup']:8.2f} "
              f"{r['period_fraction']:8.4f}")


if __name__ == "__main__":
    main()
