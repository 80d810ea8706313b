"""``powersteer check probe``: does the load cell respond? A press with the hand off the tool, the wrist sensor as
the reference (issue 18; :mod:`powersteer.probe_check`).

With ``--robot HOST`` the robot moves to the home pose (after you confirm) and presses the probe on the surface
below (a phantom, foam) until the wrist feels ``run.probe_press_force_n``, holds, and returns. Without it the
sensors are only read (``--wrist`` is then required, e.g. ``robotiq-serial:DEV``) and you press the probe's face
by hand. Exit codes: 0 the cell responds as calibrated; 4 it does not (stuck, pinned, or outside the
calibration's tolerance); 1 not judged (no press, a device problem); 2 bad input; 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from powersteer.commands._args import add_config_args
from powersteer.config import load_config

EXIT_OK, EXIT_NOT_JUDGED, EXIT_USAGE, EXIT_UNUSABLE, EXIT_INTERRUPTED = 0, 1, 2, 4, 130


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="check a device: 'check probe' presses the load cell against the wrist sensor",
                       description="Device checks. 'powersteer check probe' tells whether the load-cell probe "
                       "sensor responds to a press (the seed's saturated cell did not).")
    what = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    q = what.add_parser("probe", help="press the probe tip (hand off the tool); the wrist sensor is the reference",
                        description=__doc__.split("\n\n", 1)[1].replace("``", ""))
    q.add_argument("--probe", required=True, metavar="loadcell:DEV", help="the load cell's serial device")
    q.add_argument("--wrist", default=None, metavar="SPEC",
                   help="robotiq-tcp:HOST[:PORT] | robotiq-serial:DEV (default with --robot: robotiq-tcp:<robot>)")
    q.add_argument("--robot", default=None, metavar="HOST",
                   help="the UR controller: the robot makes the press (home pose, guarded descent, back)")
    q.add_argument("--yes", action="store_true", help="confirm the robot's moves without asking")
    q.add_argument("--json", action="store_true", help="print the verdict as one JSON object on stdout")
    add_config_args(q)
    q.set_defaults(func=run)


def _say(text: str) -> None:
    print(f"powersteer check probe: {text}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config, args.overrides)
    spec = args.probe.strip()
    if spec.partition(":")[0] != "loadcell":
        _say(f"--probe {spec}: the press check is for a load cell (loadcell:DEV); a Variense reads three axes "
             "and needs no saturation check")
        return EXIT_USAGE
    if args.wrist is None and args.robot is None:
        _say("give --robot HOST (the robot presses; the wrist defaults to the Robotiq stream through it) or "
             "--wrist SPEC (you press by hand)")
        return EXIT_USAGE
    host = args.robot
    wrist_spec = args.wrist or f"robotiq-tcp:{f'[{host}]' if ':' in host else host}:{cfg.devices.robotiq_stream_port}"
    try:
        verdict = _check(cfg, wrist_spec, spec, host, args.yes)
    except _Stop as exc:
        _say(str(exc))
        return exc.code
    except KeyboardInterrupt:
        _say("interrupted")
        return EXIT_INTERRUPTED
    if args.json:
        print(json.dumps({"probe": spec, "wrist": wrist_spec, "robot": host, **verdict.as_dict()}), flush=True)
    label = {"ok": "ok: ", "stuck": "STUCK: ", "unusable": "UNUSABLE: "}.get(verdict.status, "")
    _say(label + verdict.reason)
    if verdict.status == "ok":
        return EXIT_OK
    return EXIT_NOT_JUDGED if verdict.status == "no_press" else EXIT_UNUSABLE


class _Stop(Exception):
    def __init__(self, message: str, code: int = EXIT_NOT_JUDGED) -> None:
        super().__init__(message)
        self.code = code


def _confirm(question: str, yes: bool) -> None:
    if yes:
        _say(question.replace("?", ": confirmed by --yes"))
        return
    if not (sys.stdin.isatty() and sys.stderr.isatty()):
        raise _Stop(f"refusing to {question.rstrip('?')} without confirmation: there is no terminal to ask on; "
                    "pass --yes", EXIT_NOT_JUDGED)
    sys.stderr.write(f"powersteer check probe: {question} [y/N] ")
    sys.stderr.flush()
    if sys.stdin.readline().strip().lower() not in ("y", "yes"):
        raise _Stop("not confirmed; nothing moved")


def _check(cfg: Any, wrist_spec: str, probe_spec: str, host: str | None, yes: bool) -> Any:
    from powersteer.devices.errors import DeviceError
    from powersteer.devices.factory import open_probe, open_wrist
    from powersteer.probe_check import operator_press, robot_press

    try:
        wrist = open_wrist(wrist_spec, cfg)
        probe = open_probe(probe_spec, cfg)
    except ValueError as exc:
        raise _Stop(str(exc), EXIT_USAGE) from None
    robot = None
    readers = (("wrist", wrist_spec, wrist), ("probe", probe_spec, probe))
    try:
        for _, _, r in readers:
            r.start()
        deadline = time.monotonic() + cfg.run.first_sample_timeout_s
        for role, spec, r in readers:
            while r.latest() is None and time.monotonic() < deadline:
                time.sleep(0.01)
            if r.latest() is None:
                raise _Stop(f"{role} sensor {spec}: no sample within {cfg.run.first_sample_timeout_s:g} s "
                            f"(run.first_sample_timeout_s): {r.last_error or 'nothing received'}. Is it powered, "
                            "connected and streaming?")
        _say(f"sensors: wrist {wrist_spec}, probe {probe_spec}")
        if host is None:
            return operator_press(cfg, wrist, probe, say=_say)
        from powersteer.devices.ur import URRobot

        try:
            robot = URRobot(host, cfg)
            st = robot.robot_state()
        except DeviceError as exc:
            raise _Stop(str(exc)) from None
        if not st.running:
            raise _Stop(f"ur: the robot at {host} is not ready ({st.status}); it must be in robot mode RUNNING with "
                        "safety mode NORMAL")
        home = [float(x) for x in cfg.robot.home_tcp_pose]
        r = cfg.run
        _confirm(f"move the robot at {host} to the home pose (probe pointing down) and press the probe on the "
                 f"surface below ({r.probe_press_force_n:g} N at most, {r.probe_press_travel_m * 1e2:g} cm down at "
                 f"most, {r.probe_press_speed_mps * 1e3:g} mm/s)?", yes)
        try:
            robot.movel(home, r.home_speed_mps, r.home_accel_mps2)
            for rd in (wrist, probe):
                rd.poll()   # readings from the move: not the hands-off baseline
            return robot_press(cfg, robot, wrist, probe, say=_say)
        except DeviceError as exc:
            raise _Stop(f"the robot's move failed: {exc}") from None
    finally:
        if robot is not None:
            try:
                robot.speed_stop(cfg.safety.stop_decel_mps2)
            except (DeviceError, ValueError):
                pass
            robot.close()
        for _, _, rd in readers:
            rd.stop()
