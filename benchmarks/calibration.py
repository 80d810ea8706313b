"""Speed of the gravity calibration on the twin: robot seconds per wall second (the real-time factor).

The full default run: 32 poses x 1000 wrist samples at 100 Hz (320 s of readings alone, plus the moves
between poses), the seed-level sensor noise, the default tool, on the twin (``static`` scenario, no phantom),
through ``powersteer.calibrate.run_gravity_calibration`` — the same workflow as on the robot. The reference
is the real robot's clock, measured in the same run as the twin's simulated time: ``realtime_factor`` =
robot seconds / wall seconds. Target: >= 5.3 (the whole run in under a minute).

Run: python benchmarks/calibration.py [--json]
"""

from __future__ import annotations

import argparse
import json
import time

from powersteer.calibrate import TwinRig, run_gravity_calibration
from powersteer.config import Config
from powersteer.twin import Twin

TARGET_REALTIME_FACTOR = 320.0 / 60.0  # 320 s of readings in under a minute


def main() -> None:
    ap = argparse.ArgumentParser(description="real-time factor of the gravity calibration on the twin")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()
    cfg = Config()
    tw = Twin(cfg, "static", seed=0, phantom=False)
    tw.hold_scenario()
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    cal = run_gravity_calibration(TwinRig(tw), cfg)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    res = {
        "poses": len(cal.records),
        "samples_per_pose": cal.samples_per_pose,
        "robot_s": round(tw.time, 3),
        "wall_s": round(wall, 3),
        "cpu_s": round(cpu, 3),
        "realtime_factor": round(tw.time / wall, 2),
        "cpu_realtime_factor": round(tw.time / cpu, 2),
        "target_realtime_factor": round(TARGET_REALTIME_FACTOR, 2),
        "meets_target": tw.time / wall >= TARGET_REALTIME_FACTOR,
    }
    if args.json:
        print(json.dumps(res))
        return
    for k, v in res.items():
        print(f"{k:>24}: {v}")


if __name__ == "__main__":
    main()
