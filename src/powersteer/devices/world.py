"""The loop's world on real (or emulated) devices: a UR robot driver and its sensor readers, on ``time.monotonic``."""

from __future__ import annotations

import math
import time
from typing import Any

__all__ = ["HardwareWorld"]

_ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class HardwareWorld:
    """The loop's :class:`~powersteer.loop.World` over a robot driver and sensor readers: ``robot`` needs
    ``robot_state()``, ``speedl(twist, accel)``, ``speed_stop(decel)`` (a :class:`~powersteer.devices.ur.URRobot`);
    ``wrist``/``probe`` are started readers (``probe`` may be None).
    :attr:`t_sent` is the ``time.monotonic()`` just after the newest command returned and :attr:`sent` counts
    the commands of the current cycle (reset by :meth:`begin_cycle`). The clock (:meth:`now`) is ``time.monotonic``.
    """

    def __init__(self, robot: Any, wrist: Any, probe: Any | None = None, *, dry_run: bool = False) -> None:
        self.robot = robot
        self.wrist = wrist
        self.probe = probe
        self.dry_run = bool(dry_run)
        self.t_sent = math.nan
        self.sent = 0
        self.commands_sent = 0

    now = staticmethod(time.monotonic)

    def begin_cycle(self) -> None:
        self.sent = 0

    def robot_state(self) -> Any:
        return self.robot.robot_state()

    def poll_wrist(self) -> list:
        return self.wrist.poll()

    def poll_probe(self) -> list:
        return self.probe.poll() if self.probe is not None else []

    def speedl(self, twist_base: Any, accel: float) -> None:
        self.robot.speedl(_ZERO6 if self.dry_run else twist_base, accel)
        self._sent()

    def speed_stop(self, decel: float) -> None:
        self.robot.speed_stop(decel)
        self._sent()

    def _sent(self) -> None:
        self.t_sent = time.monotonic()
        self.sent += 1
        self.commands_sent += 1
