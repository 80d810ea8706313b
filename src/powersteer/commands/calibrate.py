"""``powersteer calibrate bias|gravity``: the wrist sensor's bias and the tool's gravity model.

Both run on the digital twin (``--sim``, the default, in simulation time) or on a UR over ur_rtde with a
wrist-sensor reader (``--robot HOST [--wrist SPEC]``), through the same code (``powersteer.calibrate``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from powersteer.config import Config, load_config


def register(sub: argparse._SubParsersAction) -> None:
    from powersteer.commands._args import add_config_args

    p = sub.add_parser("calibrate", help="sensor bias and tool-gravity identification (SPEC §3.1, §3.3)")
    csub = p.add_subparsers(dest="what", required=True)

    b = csub.add_parser("bias", help="average N hands-off samples (at home, or here with a gravity model)")
    _world_args(b)
    b.add_argument("--samples", type=int, default=None, help="samples to average (default bias.samples = 500)")
    b.add_argument("--here", action="store_true",
                   help="re-zero at the current pose instead of moving home (needs a gravity model)")
    b.add_argument("--file", default=None, metavar="TOML",
                   help="calibration file to store the bias in (default gravity.calibration_file, else "
                        "<calibration.out_dir>/calibration.toml); its gravity model is used when present")
    b.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    add_config_args(b)
    b.set_defaults(func=run_bias)

    g = csub.add_parser("gravity", help="identify the tool's mass, centre of mass and the sensor bias")
    _world_args(g)
    g.add_argument("--poses", type=int, default=None, help="static poses incl. home (default calibration.poses = 32)")
    g.add_argument("--samples", type=int, default=None,
                   help="samples averaged per pose (default calibration.samples_per_pose = 1000)")
    g.add_argument("--settle", type=float, default=None, metavar="S",
                   help="wait after each move before checking stillness (default calibration.settle_s)")
    g.add_argument("--holdout", type=int, default=None, metavar="K",
                   help="poses left out of the fit for validation (default calibration.holdout)")
    g.add_argument("--max-tilt", type=float, default=None, metavar="DEG",
                   help="largest tilt from straight down (default calibration.max_tilt_deg)")
    g.add_argument("--zeroed-at-home", action="store_true",
                   help="send the sensor's own zero command at home first, as the seed did (default: raw)")
    g.add_argument("--identify-mount", action="store_true", default=None,
                   help="also identify the sensor's mounting rotation and compare it with frames.wrist_zyx_rad")
    g.add_argument("--out", default=None, metavar="DIR",
                   help="report folder (default <calibration.out_dir>/<time>/)")
    g.add_argument("--file", default=None, metavar="TOML", help="calibration file (default DIR/calibration.toml)")
    g.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    g.add_argument("--dry-run", action="store_true", help="plan and check the pose set, do not move")
    g.add_argument("--yes", action="store_true", help="with --robot: move without asking")
    g.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    add_config_args(g)
    g.set_defaults(func=run_gravity)


def _world_args(p: argparse.ArgumentParser) -> None:
    w = p.add_mutually_exclusive_group()
    w.add_argument("--sim", action="store_true", help="the digital twin, in simulation time (the default)")
    w.add_argument("--robot", metavar="HOST", default=None, help="a UR robot (or its emulator) at HOST")
    p.add_argument("--wrist", metavar="SPEC", default=None,
                   help="wrist sensor with --robot: robotiq-tcp:HOST[:PORT] (default robotiq-tcp:<robot>) or "
                        "robotiq-serial:DEV")
    p.add_argument("--seed", type=int, default=0, help="--sim: random seed of the sensor noise (default 0)")


class _World:
    """The rig and how to close it."""

    def __init__(self, args: argparse.Namespace, cfg: Config) -> None:
        from powersteer.calibrate import TwinRig, URRig

        self._close: list[Any] = []
        if args.robot:
            from powersteer.devices.factory import open_wrist
            from powersteer.devices.ur import URRobot

            robot = URRobot(args.robot, cfg)
            self._close.append(robot.close)
            spec = args.wrist or f"robotiq-tcp:{args.robot}"
            reader = open_wrist(spec, cfg).start()
            self._close.insert(0, reader.stop)
            reader.wait_for_sample(cfg.devices.reader_connect_timeout_s + cfg.calibration.read_timeout_extra_s)
            self.rig = URRig(robot, reader, spec)
        else:
            if args.wrist:
                raise ValueError("--wrist is for --robot; the twin has its own wrist-sensor model")
            from powersteer.twin import Twin

            twin = Twin(cfg, "static", seed=args.seed, phantom=False)
            twin.hold_scenario()
            self._close.append(twin.close)
            self.rig = TwinRig(twin)
        self.real = bool(args.robot)

    def close(self) -> None:
        for fn in self._close:
            try:
                fn()
            except Exception as exc:  # noqa: BLE001 - closing must not hide the result
                print(f"powersteer calibrate: while closing: {exc}", file=sys.stderr)


def _fail(exc: Exception) -> int:
    print(f"powersteer calibrate: {exc}", file=sys.stderr)
    return 1


def _errors() -> tuple[type[Exception], ...]:
    from powersteer.devices.errors import DeviceError

    return (ValueError, DeviceError)


def run_bias(args: argparse.Namespace) -> int:
    from powersteer.calibrate import (
        CalibrationError,
        apply_calibration,
        measure_bias,
        read_calibration_file,
        save_bias,
    )
    from powersteer.core import gravity as grav
    from powersteer.core.frames import SensorMount

    cfg = load_config(args.config, args.overrides)
    path = Path(args.file or cfg.gravity.calibration_file or Path(cfg.calibration.out_dir) / "calibration.toml")
    previous = None
    if path.is_file():
        doc = read_calibration_file(path, require_gravity=False)
        if "gravity" in doc:
            cfg = apply_calibration(cfg, path)
        if "bias" in doc:
            previous = doc["bias"].get("offset")
    mount = SensorMount.from_config(cfg.frames, "wrist", cfg.robot.home_tcp_pose)
    model = grav.from_config(cfg.gravity, mount.base_R_sensor_home)
    if args.here and cfg.gravity.model == "none":
        return _fail(CalibrationError("--here: re-zeroing away from home needs a gravity model (gravity.model is "
                                      "'none'); calibrate gravity first or rebias at home"))
    try:
        world = _World(args, cfg)
    except _errors() as exc:
        return _fail(exc)
    try:
        if not args.here:
            print("moving to the home pose (probe pointing down)", file=sys.stderr)
            world.rig.move_linear(cfg.robot.home_tcp_pose, cfg.calibration.speed, cfg.calibration.accel)
        res = measure_bias(world.rig, cfg, args.samples, model, previous, settle_s=cfg.calibration.settle_s)
        save_bias(path, res)
    except _errors() as exc:
        return _fail(exc)
    finally:
        world.close()
    out = {**res.to_dict(), "file": str(path)}
    if args.json:
        print(json.dumps(out))
    else:
        f = ", ".join(f"{v:+.4f}" for v in res.offset)
        s = ", ".join(f"{v:.4f}" for v in res.std)
        print(f"bias ({res.count} samples, gravity model {res.model}): [{f}] (N, N·m)\n  std [{s}]; {res.verdict}\n"
              f"  change of the compensated wrench against the stored bias: "
              f"[{', '.join(f'{v:+.4f}' for v in res.step)}]\n  saved to {path}")
    return 0


def run_gravity(args: argparse.Namespace) -> int:
    from powersteer.calibrate import default_out_dir, plan_poses, report_text, run_gravity_calibration, write_report

    cfg = load_config(args.config, args.overrides)
    try:
        plan = plan_poses(cfg, args.poses, args.holdout, args.max_tilt)
    except ValueError as exc:
        return _fail(exc)
    print(f"pose set: {plan.describe()}", file=sys.stderr)
    if args.dry_run:
        return 0
    if args.robot and not args.yes:
        answer = input(f"move the robot at {args.robot} through {len(plan.poses)} poses "
                       f"(tilts up to {float(plan.tilt_deg.max()):.0f} deg) at {cfg.calibration.speed} m/s? [y/N] ")
        if answer.strip().lower() not in ("y", "yes"):
            print("powersteer calibrate: not moving", file=sys.stderr)
            return 1
    try:
        world = _World(args, cfg)
    except _errors() as exc:
        return _fail(exc)

    def progress(i: int, K: int, rec: Any) -> None:
        print(f"  pose {i + 1:>3}/{K}: tilt {rec.tilt_deg:5.1f} deg toward {rec.azimuth_deg:6.1f} deg"
              f"{' (held out)' if rec.holdout else ''}", file=sys.stderr)

    try:
        cal = run_gravity_calibration(world.rig, cfg, plan=plan, samples=args.samples, settle_s=args.settle,
                                      zeroed_at_home=args.zeroed_at_home, identify_mount=args.identify_mount,
                                      progress=progress)
        out = Path(args.out) if args.out else default_out_dir(cfg)
        files = write_report(cal, out, args.file, plots=not args.no_plots)
    except _errors() as exc:
        return _fail(exc)
    finally:
        world.close()
    if args.json:
        print(json.dumps({**cal.summary(), "files": files}))
    else:
        print(report_text(cal))
        print(f"calibration file: {files['calibration_file']} (set gravity.calibration_file to use it)\n"
              f"report: {out}/")
    return 0
