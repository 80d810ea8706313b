"""Cost of the digital twin per control cycle, and the real-time factor of the control loop on it.

All on ``circles`` at 500 Hz control / 2 kHz physics (4 ``mj_step`` per cycle), the default config.

1. **Twin alone**: each cycle does what the control loop asks of the twin: ``robot_state()``,
   ``poll_wrist()``, ``poll_probe()``, ``speedl()`` (a twist that follows the hand with the seed's
   deadband law on the noise-free truth, so the robot really moves and the hand really pulls) and
   ``advance(period)``. Median, p90 and mean wall µs per cycle and the mean CPU µs (``thread_time``;
   on a shared machine the wall numbers include waiting for a core).
2. **Loop, no recording**: ``powersteer.sim.run_sim`` (rebias, arm, the whole scenario through the
   project's loop and full controller) with ``record=False``: ``loop_realtime_factor`` = simulated
   scenario seconds per wall second. Target >= 15x (<= 133 µs per 2 ms cycle).
3. **Loop with recording**: the same with ``record=True`` (what ``powersteer sim`` does, without the
   plots and snapshot): ``recorded_realtime_factor`` (target >= 8x), ``recorded_read_log_s`` (the
   summary's read-back of the log), ``recorded_total_s`` (the whole ``run_sim`` call) and the log size.
4. **Per-cycle split** (one more recorded run with timers around each part, scenario cycles only):
   µs per cycle in the twin (``advance`` and the world calls), the controller (``update``/``ingest``),
   the recorder (the truth accessor plus every ``Recorder`` call) and the loop's own code (the rest;
   it also carries the timers' own cost, ~1 µs), in wall µs; the whole cycle also in thread CPU µs
   (``thread_time``, robust to other processes).

Runs 2 and 3 are repeated ``--repeat`` times (interleaved); the best and the median factor are
reported (the best is what the machine can do; the median shows the load of the moment), and the
best factor in thread CPU time over the scenario (``*_cpu_realtime_factor``: simulated seconds per
CPU second between the first and last progress callbacks; less sensitive to other processes).

Run: python benchmarks/twin_realtime.py [--seconds S] [--repeat N] [--set KEY=VALUE ...] [--json]
(``--set`` overrides the configuration, e.g. ``--set twin.physics.noslip_iterations=3``.)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from powersteer.config import Config, load_config
from powersteer.twin import Twin

SCENARIO = "circles"
#: configuration overrides (--set)
OVERRIDES: list[str] = []


def _config() -> Config:
    return load_config(overrides=OVERRIDES) if OVERRIDES else Config()


def twin_alone(seconds: float) -> dict:
    cfg = _config()
    tw = Twin(cfg, SCENARIO, seed=0)
    T = cfg.control.period_s
    alpha, eta = 0.0125, np.array([0.95, 0.95, 0.25])
    n = int(round(min(seconds, tw.duration) / T))
    cost = np.empty(n)
    cpu_cost = 0.0
    truth_every = 10  # the stand-in law reads the truth every 10th cycle (outside the timed region)
    v = np.zeros(6)
    for k in range(n):
        if k % truth_every == 0:
            F = tw.truth()["hand_wrench_base"][:3]
            a = np.abs(F)
            v = np.r_[np.where(a > eta, np.sign(F) * alpha * (a - eta), 0.0), 0.0, 0.0, 0.0]
        c0 = time.thread_time()
        t0 = time.perf_counter()
        tw.robot_state()
        tw.poll_wrist()
        tw.poll_probe()
        tw.speedl(v, 2.5)
        tw.advance(T)
        cost[k] = time.perf_counter() - t0
        cpu_cost += time.thread_time() - c0
    us = cost * 1e6
    return {
        "cycles": n,
        "physics_steps_per_cycle": int(round(T / cfg.twin.physics.timestep_s)),
        "twin_median_us": round(float(np.median(us)), 1),
        "twin_p90_us": round(float(np.percentile(us, 90)), 1),
        "twin_mean_us": round(float(us.mean()), 1),
        "twin_cpu_mean_us": round(cpu_cost / n * 1e6, 1),  # CPU time: robust to other processes
        "twin_realtime_factor": round(T / float(cost.mean()), 1),
    }


def _run_sim(record: bool) -> dict:
    from powersteer.sim import run_sim

    marks: list[tuple[float, float]] = []  # (sim time into the scenario, thread CPU s) at progress calls

    def progress(t: float, _total: float, _cmd: object) -> None:
        marks.append((t, time.thread_time()))

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        s = run_sim(_config(), SCENARIO, out_dir=d, record=record, plots=False, snapshot=False, progress=progress)
        total = time.perf_counter() - t0
        size = (Path(d) / "log.mcap").stat().st_size if record else 0
    (ta, ca), (tb, cb) = marks[0], marks[-1]
    return {"rtf": s["realtime_factor"], "cpu_rtf": (tb - ta) / (cb - ca) if cb > ca else None,
            "total_s": total, "sim_s": s["sim_seconds"], "log_bytes": size}


def loops(repeat: int) -> dict:
    """Runs 2 and 3, interleaved so both see the same machine load."""
    import powersteer.record as record

    bare, rec, read_s = [], [], []
    real_read = record.read_log

    def timed_read(path):  # noqa: ANN001, ANN202 - the summary's read-back, timed
        t0 = time.perf_counter()
        out = real_read(path)
        read_s.append(time.perf_counter() - t0)
        return out

    import powersteer.session.summary as summ

    summ.read_log = timed_read
    try:
        for _ in range(repeat):
            bare.append(_run_sim(False))
            rec.append(_run_sim(True))
    finally:
        summ.read_log = real_read
    best_rec = max(rec, key=lambda r: r["rtf"])
    return {
        "loop_realtime_factor": max(r["rtf"] for r in bare),
        "loop_realtime_factor_median": statistics.median(r["rtf"] for r in bare),
        "loop_cpu_realtime_factor": round(max(r["cpu_rtf"] for r in bare), 2),
        "loop_sim_seconds": bare[0]["sim_s"],
        "recorded_realtime_factor": best_rec["rtf"],
        "recorded_realtime_factor_median": statistics.median(r["rtf"] for r in rec),
        "recorded_cpu_realtime_factor": round(max(r["cpu_rtf"] for r in rec), 2),
        "recorded_total_s": round(min(r["total_s"] for r in rec), 3),
        "recorded_read_log_s": round(min(read_s), 3),
        "recorded_log_kib": round(best_rec["log_bytes"] / 1024, 1),
    }


class _Timer:
    """Accumulates the wall nanoseconds of the calls it wraps."""

    __slots__ = ("wall", "calls")

    def __init__(self) -> None:
        self.wall = self.calls = 0

    def wrap(self, fn):  # noqa: ANN001, ANN202
        pc = time.perf_counter_ns

        def timed(*a, **k):  # noqa: ANN002, ANN003, ANN202
            t0 = pc()
            try:
                return fn(*a, **k)
            finally:
                self.wall += pc() - t0
                self.calls += 1

        return timed


class _Proxy:
    """Forwards attribute reads to ``target``; every method read through it is timed by ``timer``."""

    def __init__(self, target, timer: _Timer) -> None:  # noqa: ANN001
        object.__setattr__(self, "_target", target)
        object.__setattr__(self, "_timer", timer)

    def __getattr__(self, name: str):  # noqa: ANN204
        value = getattr(self._target, name)
        if callable(value) and not isinstance(value, type):
            value = self._timer.wrap(value)
            object.__setattr__(self, name, value)  # wrapped once
        return value


def split() -> dict:
    """One recorded run like ``run_sim``'s, with the twin, controller and recorder timed apart."""
    from powersteer.config import dump_toml
    from powersteer.core.controller import Controller
    from powersteer.loop import ControlLoop
    from powersteer.record import Recorder
    from powersteer.session.twin import truth_fn as _truth_fn

    cfg = _config()
    period = cfg.control.period_s
    t_twin, t_ctl, t_rec = _Timer(), _Timer(), _Timer()
    with tempfile.TemporaryDirectory() as d:
        twin = Twin(cfg, scenario=SCENARIO, seed=0)
        twin.hold_scenario()
        ctl = Controller(cfg.controller_params())
        rec = Recorder(os.path.join(d, "log.mcap"), metadata={
            "scenario": SCENARIO, "seed": "0", "world": "twin", "config_toml": dump_toml(cfg)}, config=cfg.record)
        world, ctl_p, rec_p = _Proxy(twin, t_twin), _Proxy(ctl, t_ctl), _Proxy(rec, t_rec)
        truth = t_rec.wrap(_truth_fn(twin))
        loop = ControlLoop(cfg, ctl_p, world, rec_p, truth=truth)
        advance = t_twin.wrap(twin.advance)
        ctl.start_rebias()
        while ctl.rebiasing:
            advance(period)
            loop.step(twin.time)
        if not ctl.last_rebias.applied or not ctl.arm():
            raise RuntimeError("split: rebias or arming failed")
        twin.start_scenario()
        for tm in (t_twin, t_ctl, t_rec):
            tm.wall = 0
        n = int(round(twin.duration / period))
        w0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        for _ in range(n):
            advance(period)
            loop.step(twin.time)
        wall, cpu = time.perf_counter_ns() - w0, time.thread_time_ns() - c0
        rec.close()
        twin.close()
    parts = {name: tm.wall for name, tm in (("twin", t_twin), ("controller", t_ctl), ("recorder", t_rec))}
    parts["loop"] = wall - sum(parts.values())
    out: dict = {"split_cycles": n}
    out.update({f"split_us_{name}": round(ns / n / 1e3, 1) for name, ns in parts.items()})
    out["split_us_cycle"] = round(wall / n / 1e3, 1)
    out["split_cpu_us_cycle"] = round(cpu / n / 1e3, 1)  # thread CPU time: robust to other processes
    out["split_realtime_factor"] = round(period * 1e9 * n / wall, 2)
    out["split_cpu_realtime_factor"] = round(period * 1e9 * n / cpu, 2)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=7.5, help="sim seconds of the twin-alone run")
    ap.add_argument("--repeat", type=int, default=5, help="runs of each loop variant (best and median reported)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="configuration override")
    args = ap.parse_args()
    OVERRIDES[:] = args.set
    if args.repeat < 1:
        ap.error(f"--repeat must be >= 1, got {args.repeat}")
    out = twin_alone(args.seconds)
    out.update(loops(args.repeat))
    out.update(split())
    if args.json:
        print(json.dumps(out))
    else:
        for k, val in out.items():
            print(f"{k:34s} {val}")


if __name__ == "__main__":
    main()
