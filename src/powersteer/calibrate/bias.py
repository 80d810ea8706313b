"""The wrist sensor's bias (SPEC §3.1): average N still samples, less the gravity model's expected reading."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from powersteer.calibrate._common import CalibrationError, _now
from powersteer.calibrate.poses import _read_timeout, wait_still
from powersteer.calibrate.rig import CalibrationRig
from powersteer.config import Config
from powersteer.core import gravity as grav
from powersteer.core.bias import BiasEstimator, rebias_at_pose
from powersteer.core.frames import (
    SensorMount,
    pose_to_matrix,
)

__all__ = ["BiasCalibration", "measure_bias"]


@dataclass(frozen=True)
class BiasCalibration:
    """A rebias: the offset to subtract from raw readings, and how it was obtained."""

    offset: np.ndarray              # (6,) sensor frame
    std: np.ndarray                 # (6,)
    count: int
    ok: bool
    verdict: str
    tcp_pose: np.ndarray
    base_R_sensor: np.ndarray
    model: str                      # gravity model the expected wrench came from ("none": plain mean)
    step: np.ndarray                # change of the compensated wrench against the previous offset
    date: str
    robot_name: str
    sensor_name: str

    def to_dict(self) -> dict:
        return {"offset": self.offset.tolist(), "std": self.std.tolist(), "count": self.count, "ok": self.ok,
                "verdict": self.verdict, "tcp_pose": self.tcp_pose.tolist(), "model": self.model,
                "step": self.step.tolist(), "date": self.date, "robot": self.robot_name,
                "sensor": self.sensor_name}


def measure_bias(rig: CalibrationRig, cfg: Config, samples: int | None = None,
                 model: grav.GravityModel | None = None, previous_offset: Sequence[float] | None = None,
                 settle_s: float = 0.0) -> BiasCalibration:
    """Average ``samples`` readings where the robot is now (still, hands off).

    ``model``: the known gravity model (default: ``cfg.gravity`` through ``from_config``; ``NullGravityModel``
    for a plain mean). Each reading is reduced by ``model.expected_wrench(base_R_sensor)`` first, so the
    offset is right at any orientation, and ``step`` (against ``previous_offset``) is only the drift since.
    Raises :class:`CalibrationError` when the robot or the readings are not still (a hand on the tool).
    """
    n = cfg.bias.samples if samples is None else int(samples)
    mount = SensorMount.from_config(cfg.frames, "wrist", cfg.robot.home_tcp_pose)
    if model is None:
        model = grav.from_config(cfg.gravity, mount.base_R_sensor_home)
    wait_still(rig, cfg, settle_s)
    st = rig.robot_state()
    R_tcp, _ = pose_to_matrix(st.tcp_pose)
    R = mount.base_R_sensor(R_tcp)
    W = rig.read_wrench(n, _read_timeout(cfg, n))
    st2 = rig.robot_state()
    moved = float(np.linalg.norm(np.asarray(st2.tcp_pose[:3]) - np.asarray(st.tcp_pose[:3])))
    if moved > cfg.calibration.still_linear_mps * (n / cfg.sensors.wrist_rate_hz):
        raise CalibrationError(f"bias: the robot moved {moved * 1000:.1f} mm while averaging; hold it still")
    est = BiasEstimator(n, cfg.bias.max_force_std_n, cfg.bias.max_torque_std_nm, dim=6)
    expected = model.expected_wrench(R)
    for w in W:
        est.add(w, expected)
    res = est.result()
    if not res.ok:
        raise CalibrationError(f"bias refused: {res.verdict}")
    rb = rebias_at_pose(res.mean + expected, expected,
                        None if previous_offset is None else np.asarray(previous_offset, dtype=float))
    return BiasCalibration(rb.offset, res.std, res.count, res.ok, res.verdict, np.asarray(st.tcp_pose, dtype=float),
                           R, model.kind or "none", rb.step, _now(), rig.robot_name, rig.sensor_name)

