"""Calibration workflows: the wrist sensor's bias, and the tool's gravity model, on any robot.

Both run on a :class:`CalibrationRig` (move to a pose, wait, read N wrist samples, the current pose), so
the same code drives the digital twin in-process (:class:`TwinRig`), the emulated bench and a real UR5
over ur_rtde with a wrist-sensor reader (:class:`URRig`).

**Bias** (SPEC §3.1; :func:`measure_bias`). With the robot still and hands off, average N samples. With a
gravity model known, each sample is first reduced by the model's expected hand-free reading at its
orientation (``powersteer.core.bias``), so re-zeroing anywhere gives the offset that keeps the
compensated wrench continuous: no gravity-sized jump.

**Gravity** (SPEC §3.3; :func:`run_gravity_calibration`). A pose set is generated
(:func:`plan_poses`): the home pose (probe straight down) and tilts of the probe away from it, spread
over a spherical cap of half-angle ``calibration.max_tilt_deg`` (equal-area rings, golden-angle
azimuths), each turned about a pivot (the wrist-sensor origin) so the flange stays near home. The set's
spread and condition number are checked for both models *before the robot moves*
(:func:`powersteer.core.gravity.check_pose_set`); a set that cannot identify the parameters is refused
with the reason. Then each pose: moveL at a safe speed, settle, wait until the TCP is still, read N
samples, check their scatter and drift (a hand or a moving robot shows up there). Two models are fitted
on all poses but the held-out ones:

* the seed's (weight, c_x, c_y) on readings zeroed at home (the home pose's mean is subtracted, as the
  seed's rebias did; with ``zeroed_at_home`` the sensor's own zero command is sent at home first);
* the ten-parameter model (m, c, force and torque bias) on the readings as recorded.

The held-out poses give the validation residual. Per pose, the residual is compared with the noise
floor (the standard error of that pose's mean): a residual RMS many times the floor is a pose-dependent
load the model cannot explain (cable drag in the seed's Fig. 17), and the report says so, naming the
worst orientations.

The calibration file (TOML; :func:`write_calibration_file`) holds the date, robot, sensor, pose count,
both models' parameters with standard errors, per-pose residuals, and the last bias. A configuration
takes its gravity parameters from it with :func:`apply_calibration` (called where a Controller is
built from a command line: ``powersteer.sim.run_sim``, and ``powersteer run``).

One module per part: :mod:`.rig` (the robot and sensor a calibration drives), :mod:`.poses` (pose sets and
measuring at one pose), :mod:`.bias`, :mod:`.gravity` (the workflow), :mod:`.file` (the calibration file
and applying it to a configuration), :mod:`.report` (the report folder). Every public name is importable
from ``powersteer.calibrate`` itself.
"""

from __future__ import annotations

from powersteer.calibrate._common import FILE_FORMAT, CalibrationError
from powersteer.calibrate.bias import BiasCalibration, measure_bias
from powersteer.calibrate.file import (
    apply_calibration,
    apply_calibration_to_twin,
    read_calibration_file,
    save_bias,
    write_calibration_file,
)
from powersteer.calibrate.gravity import GravityCalibration, run_gravity_calibration
from powersteer.calibrate.poses import (
    PosePlan,
    PoseRecord,
    plan_from_poses,
    plan_poses,
    record_pose,
    tilted_pose,
    wait_still,
)
from powersteer.calibrate.report import default_out_dir, report_text, write_report
from powersteer.calibrate.rig import CalibrationRig, TwinRig, URRig

__all__ = [
    "CalibrationError",
    "CalibrationRig",
    "TwinRig",
    "URRig",
    "PosePlan",
    "PoseRecord",
    "BiasCalibration",
    "GravityCalibration",
    "plan_poses",
    "plan_from_poses",
    "tilted_pose",
    "wait_still",
    "record_pose",
    "measure_bias",
    "run_gravity_calibration",
    "write_calibration_file",
    "read_calibration_file",
    "save_bias",
    "apply_calibration",
    "apply_calibration_to_twin",
    "write_report",
    "report_text",
    "default_out_dir",
    "FILE_FORMAT",
]
