"""The rig: what a calibration needs of a robot and its wrist sensor (the twin in-process, or a UR and a reader)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from powersteer.calibrate._common import CalibrationError
from powersteer.core.types import RobotState

__all__ = ["CalibrationRig", "TwinRig", "URRig"]


@runtime_checkable
class CalibrationRig(Protocol):
    """A robot with a wrist sensor, as a calibration sees it."""

    #: what the robot is ("twin", "ur:192.168.1.10") and what the sensor is, for the calibration file
    robot_name: str
    sensor_name: str

    def robot_state(self) -> RobotState:
        """TCP pose and twist (base frame), running flag."""
        ...

    def joint_positions(self) -> np.ndarray:
        ...

    def move_linear(self, pose6: Sequence[float], speed: float, accel: float) -> None:
        """moveL to ``pose6``; returns when the move has finished."""
        ...

    def wait(self, seconds: float) -> None:
        """Let ``seconds`` pass with the robot holding its pose."""
        ...

    def read_wrench(self, n: int, timeout_s: float) -> np.ndarray:
        """The next ``n`` wrist samples (n, 6), sensor frame, taken after this call started."""
        ...

    def zero_sensor(self) -> None:
        """The sensor's own zero command (Robotiq ``SET ZRO``)."""
        ...


class TwinRig:
    """The digital twin, in-process: time is simulation time, so a calibration runs faster than real time."""

    robot_name = "twin"

    def __init__(self, twin: Any) -> None:
        self.twin = twin
        self.sensor_name = "twin wrist-sensor model (Robotiq FT-150)"
        self.rate_hz = float(twin.cfg.sensors.wrist_rate_hz)

    def robot_state(self) -> RobotState:
        return self.twin.robot_state()

    def joint_positions(self) -> np.ndarray:
        return self.twin.joint_positions()

    def move_linear(self, pose6: Sequence[float], speed: float, accel: float) -> None:
        try:
            self.twin.movel(pose6, speed, accel)
        except ValueError as exc:
            raise CalibrationError(f"twin movel to {np.round(pose6, 4).tolist()} failed: {exc}") from None

    def wait(self, seconds: float) -> None:
        self.twin.advance(seconds)

    def read_wrench(self, n: int, timeout_s: float) -> np.ndarray:
        tw = self.twin
        tw.poll_wrist()  # drop what arrived before this call
        out: list[np.ndarray] = []
        t_end = tw.time + timeout_s
        while len(out) < n:
            if tw.time > t_end:
                raise CalibrationError(f"twin: only {len(out)} of {n} wrist samples in {timeout_s:.1f} s")
            tw.advance((n - len(out)) / self.rate_hz)
            out.extend(s.wrench_sensor for s in tw.poll_wrist())
        return np.array(out[:n])

    def zero_sensor(self) -> None:
        self.twin.zero_wrist_sensor()


class URRig:
    """A UR robot (``powersteer.devices.ur.URRobot``) and a started wrist-sensor reader.

    While waiting and reading, the robot's state is read every RTDE period, which feeds the control
    script's watchdog (see ``URRobot``).
    """

    def __init__(self, robot: Any, wrist_reader: Any, sensor_name: str = "") -> None:
        self.robot = robot
        self.reader = wrist_reader
        self.robot_name = f"ur:{getattr(robot, 'host', '?')}"
        self.sensor_name = sensor_name or f"{getattr(wrist_reader, 'kind', 'wrist')}:" \
                                          f"{getattr(wrist_reader, 'address', '?')}"
        self.period_s = 1.0 / float(getattr(robot, "frequency_hz", 125.0))

    def robot_state(self) -> RobotState:
        return self.robot.robot_state()

    def joint_positions(self) -> np.ndarray:
        return self.robot.joint_positions()

    def move_linear(self, pose6: Sequence[float], speed: float, accel: float) -> None:
        self.robot.movel(list(map(float, pose6)), speed, accel)

    def wait(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.robot.robot_state()  # feeds the watchdog
            time.sleep(min(self.period_s, max(end - time.monotonic(), 0.0)))

    def read_wrench(self, n: int, timeout_s: float) -> np.ndarray:
        self.reader.poll()  # drop what arrived before this call
        out: list[np.ndarray] = []
        nan = 0
        end = time.monotonic() + timeout_s
        while len(out) < n:
            if time.monotonic() > end:
                why = getattr(self.reader, "last_error", None) or "no error reported"
                raise CalibrationError(f"{self.sensor_name}: only {len(out)} of {n} wrist samples in "
                                       f"{timeout_s:.1f} s ({nan} NaN; {why}); is the sensor streaming?")
            self.robot.robot_state()
            for s in self.reader.poll():
                w = np.asarray(s.wrench_sensor, dtype=float)
                if np.all(np.isfinite(w)):
                    out.append(w)
                else:
                    nan += 1
            time.sleep(self.period_s)
        return np.array(out[:n])

    def zero_sensor(self) -> None:
        self.reader.zero()

