"""The main job on the digital twin: the seed's start-up, then a scenario, all through the one loop.

:func:`run_sim` does what ``powersteer run`` does on a real robot, in simulation time:

1. build the twin at the home pose (probe pointing down), hands off;
2. rebias both sensors there (``bias.samples`` readings each, stillness checked; SPEC §3.1);
3. arm, start the scenario's hand, and run the control loop until the scenario ends (or ``seconds``);
4. write the MCAP log, ``summary.json`` and the plots to the output folder, and return the summary.

Nothing sleeps unless ``realtime``: the loop advances the twin by one control period per cycle, so it
runs as fast as the machine allows and a seed gives the same result on every run.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

from powersteer.config import Config, dump_toml
from powersteer.core.controller import Controller
from powersteer.correction.io import attach_probe_correction
from powersteer.loop import CollectorFreeze, ControlLoop
from powersteer.record import Recorder, read_log

__all__ = ["run_sim", "SimError", "default_out_dir"]


class SimError(RuntimeError):
    """The simulated run could not start or finish; the message says why."""


def default_out_dir(scenario: str) -> Path:
    return Path("runs") / f"{datetime.now().strftime('%Y%m%d-%H%M%S')}-{scenario}"


def _truth_fn(twin: Any) -> Callable[[], dict]:
    """The ground truth the loop records each cycle: the twin's lean accessor when it has one (the same
    values as the full :meth:`Twin.truth`, a fraction of its cost)."""
    lean = getattr(twin, "truth_record", None)
    if lean is not None:
        return lean

    def truth() -> dict:
        tr = twin.truth()
        return {
            "hand_wrench_base": tr["hand_wrench_base"],          # force; torque about the wrist-sensor origin
            "probe_force_base": tr["probe_contact_force_base"],  # the patient's force on the probe
            "tcp_pose": tr["tcp_pose"],
            "hand_force_handle_base": tr["hand_force_handle_base"],
            "grip": bool(tr["grip"]),
            "penetration_m": tr["penetration_m"],
            "phantom_surface_z": tr["phantom_surface_z"],
            "segment": tr["segment"],
        }

    return truth


def run_sim(
    cfg: Config,
    scenario: str,
    *,
    seconds: float | None = None,
    seed: int = 0,
    out_dir: str | Path | None = None,
    realtime: bool = False,
    progress: Callable[[float, float, Any], None] | None = None,
    plots: bool = True,
    snapshot: bool = True,
    record: bool = True,
) -> dict[str, Any]:
    """Run ``scenario`` on the twin; return the summary (see :func:`powersteer.analysis.metrics.summarize`)."""
    from powersteer.analysis.metrics import segment_summary, summarize
    from powersteer.calibrate import apply_calibration
    from powersteer.twin import Twin

    cfg = apply_calibration(cfg)  # gravity.calibration_file set: the gravity parameters come from that file
    if seconds is not None and not seconds > 0:
        raise SimError(f"--seconds must be positive, got {seconds}")
    out = Path(out_dir) if out_dir is not None else default_out_dir(scenario)
    out.mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()

    twin = Twin(cfg, scenario=scenario, seed=seed)
    twin.hold_scenario()
    ctl = Controller(cfg.controller_params())
    attach_probe_correction(ctl, cfg)  # probe_correction.file set: the probe readings are corrected (SPEC §4)
    period = cfg.control.period_s
    rec = None
    if record:
        rec = Recorder(out / "log.mcap", metadata={
            "scenario": scenario, "seed": str(seed), "world": "twin", "config_toml": dump_toml(cfg),
        }, config=cfg.record)
    loop = ControlLoop(cfg, ctl, twin, rec, truth=_truth_fn(twin) if record else None)

    def tick() -> None:
        twin.advance(period)
        ctl.hands_off = not twin.operator.grip   # the twin's grip: probe_correction.online.hands_off = "external"
        loop.step(twin.time)
        if realtime:
            lag = (wall0 + twin.time) - time.perf_counter()
            if lag > 0:
                time.sleep(lag)

    collector = CollectorFreeze()
    try:
        # -- the seed's start-up: rebias at home, hands off, robot still
        loop.event(twin.time, "rebias: hands off, robot still")
        ctl.start_rebias()
        bias_timeout = 2.0 * cfg.bias.samples / min(cfg.sensors.wrist_rate_hz, cfg.sensors.probe_rate_hz) + 1.0
        t_bias_end = twin.time + bias_timeout
        while ctl.rebiasing:
            if twin.time > t_bias_end:
                raise SimError(f"rebias did not finish within {bias_timeout:.1f} s of sim time: no sensor samples?")
            tick()
        rb = ctl.last_rebias
        loop.event(twin.time, f"rebias: {rb.message}")
        if not rb.applied:
            raise SimError(f"rebias refused: {rb.message}")
        # -- arm and run the scenario
        if not ctl.arm():
            raise SimError("the controller refused to arm (a fault is latched)")
        loop.event(twin.time, "armed")
        t0 = twin.time
        collector.freeze()   # the set-up's objects out of the collector's walks while the scenario runs
        wall_scenario0 = time.perf_counter()
        twin.start_scenario()
        duration = seconds if seconds is not None else twin.duration
        n_cycles = int(round(duration / period))
        for k in range(n_cycles):
            tick()
            if progress is not None and (k % 250 == 0 or k == n_cycles - 1):
                progress(twin.time - t0, duration, loop.last_command)
        loop.event(twin.time, "scenario done")
        sim_seconds = twin.time - t0
        wall_scenario = time.perf_counter() - wall_scenario0
    except BaseException as exc:
        # Ctrl-C, SIGTERM (the CLI raises KeyboardInterrupt for it) or an error in the loop: the robot is
        # stopped first, the stop recorded as the last command, then the log is closed (below)
        _stop_robot(cfg, twin, ctl, rec, f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__)
        raise
    finally:
        collector.release()
        if rec is not None:
            rec.close()
    wall = time.perf_counter() - wall0

    summary: dict[str, Any] = {
        "scenario": scenario,
        "seed": seed,
        "sim_seconds": round(sim_seconds, 6),
        "wall_seconds": round(wall, 3),
        # simulated scenario seconds per wall second of the scenario's loop (start-up and output excluded)
        "realtime_factor": round(sim_seconds / wall_scenario, 2) if wall_scenario > 0 else None,
        "control_rate_hz": cfg.control.rate_hz,
        "filter": cfg.filter.kind,
        "law": cfg.law.kind,
        "rebias": {"wrist_offset": ctl.wrist_offset.round(6).tolist(),
                   "probe_offset": ctl.probe_offset.round(6).tolist()},
        "loop": {"cycles": loop.stats.cycles, "wrist_samples": loop.stats.wrist_samples,
                 "probe_samples": loop.stats.probe_samples, "stops_sent": loop.stats.stops_sent},
        "out_dir": str(out),
    }
    if record:
        log = read_log(out / "log.mcap")
        # the scenario's window: from the first cycle after arming to the end
        windowed = {name: tab.window(t0 + 0.5 * period, t0 + sim_seconds + 1e-9) for name, tab in log.items()}
        summary["metrics"] = summarize(windowed, scenario, config=cfg)
        summary["segments"] = segment_summary(windowed, config=cfg)
        if plots:
            summary["plots"] = _plots(windowed, out, cfg)
    else:
        summary["metrics"] = None
        summary["segments"] = None
    if snapshot:
        summary["snapshot"] = _snapshot(twin, out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
    twin.close()
    return summary


def _stop_robot(cfg: Config, twin: Any, ctl: Controller, rec: Recorder | None, why: str) -> None:
    """speedStop, then (if recording) a zero command (``NOT_ARMED``) and a ``stop:`` event at the same time."""
    from powersteer.core.types import Command, Reason

    ctl.disarm()
    try:
        twin.speed_stop(cfg.safety.stop_decel_mps2)
    finally:
        if rec is not None:
            rec.command(twin.time, Command([0.0] * 6, (Reason.NOT_ARMED,)))
            rec.event(twin.time, f"stop: {why}; speed_stop sent")


def _plots(tables: dict, out: Path, cfg: Config) -> list[str]:
    from powersteer.analysis import plots

    paths = [out / "forces.png", out / "velocity.png", out / "contact_force.png"]
    plots.plot_forces(tables, paths[0], cfg)
    plots.plot_velocity(tables, paths[1])
    if "/truth" in tables or len(tables.get("/probe/raw", ())) > 0:
        plots.plot_contact_force(tables, paths[2], cfg)
    return [str(p) for p in paths if p.exists()]


def _snapshot(twin: Any, out: Path) -> str | None:
    from powersteer.twin import RenderUnavailable

    path = out / "snapshot.png"
    try:
        twin.render_snapshot(path)
    except RenderUnavailable as exc:
        return f"unavailable: {exc}"
    return str(path)


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"cannot write {type(o).__name__} to JSON")
