"""Run the UR emulator (twin + hub + :class:`~powersteer.emulators.ur.UrEmulator`) in its own process.

ur_rtde's Python constructors (``RTDEReceiveInterface(...)``, ``RTDEControlInterface(...)``) keep the GIL
while they wait for the controller's answers, so a client and an emulator in one Python process deadlock:
the emulator's threads never run. The emulator therefore runs in a child process (``spawn``), and the parent
talks to it through a pipe: :meth:`UrEmulatorProcess.call` runs one of the child's inspection or fault
methods (:data:`REMOTE_METHODS`) and returns its (picklable) result.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from powersteer.config import Config
from powersteer.emulators.child import ChildEmulator, report_start_failure, serve, stop_child

__all__ = ["UrEmulatorProcess", "REMOTE_METHODS", "stop_child"]

#: what the parent may ask the child to do
REMOTE_METHODS = (
    "state",
    "pose_at",
    "stats",
    "stall",
    "protective_stop",
    "unlock_protective_stop",
    "disconnect_all",
    "set_noise",
    "truth",
    "scripts",
    "wrist_raw",
    "pause",
    "resume",
)


class _Remote:
    """The child's side: the methods the parent can call."""

    def __init__(self, emu: Any) -> None:
        self.emu = emu
        self.hub = emu.hub

    def state(self) -> dict:
        with self.hub.lock:
            tw = self.hub.twin
            st = tw.robot_state()
            return {
                "t": st.t,
                "tcp_pose": st.tcp_pose.copy(),
                "tcp_twist": st.tcp_twist.copy(),
                "running": st.running,
                "status": st.status,
                "q": tw.joint_positions(),
                "mode": tw.robot.mode,
                "runtime_state": self.emu.runtime_state,
            }

    def pose_at(self, timestamp: float) -> Any:
        p = self.emu.pose_at(timestamp)
        return None if p is None else np.array(p)

    def stats(self) -> dict:
        return self.emu.stats()

    def stall(self, seconds: float) -> None:
        self.emu.stall(seconds)

    def protective_stop(self) -> None:
        self.emu.protective_stop()

    def unlock_protective_stop(self) -> None:
        self.hub.call(self.hub.twin.unlock_protective_stop)

    def disconnect_all(self) -> None:
        self.emu.disconnect_all()

    def set_noise(self, enabled: bool) -> None:
        self.hub.call(self.hub.twin.set_noise, enabled)

    def truth(self) -> dict:
        return self.hub.call(self.hub.twin.truth)

    def scripts(self) -> list[str]:
        return list(self.emu.scripts)

    def wrist_raw(self) -> np.ndarray:
        with self.hub.lock:
            return np.array(self.hub.twin.wrist.last_raw, dtype=float)

    def pause(self) -> None:
        self.hub.pause()

    def resume(self) -> None:
        self.hub.resume()


def _child_main(conn: Any, cfg_json: str, host: str, generation: str | None, scenario: str, seed: int,
                time_scale: float, allow_remote: bool, noise: bool) -> None:
    try:
        from powersteer.emulators.hub import TwinHub
        from powersteer.emulators.ur import UrEmulator
        from powersteer.twin import Twin

        cfg = Config.model_validate_json(cfg_json)
        twin = Twin(cfg, scenario, seed)
        twin.set_noise(noise)
        hub = TwinHub(twin, time_scale)
        emu = UrEmulator(hub, host, generation, allow_remote=allow_remote)
        emu.start()
    except BaseException as exc:  # noqa: BLE001 - reported to the parent
        report_start_failure(conn, exc)
        return
    remote = _Remote(emu)

    def close() -> None:
        emu.stop()
        hub.stop()

    serve(conn, emu.host, REMOTE_METHODS, "method", lambda name, args: getattr(remote, name)(*args), hub, close)


class UrEmulatorProcess(ChildEmulator):
    """A UR emulator on ``host`` in a child process. Use as a context manager or ``start()``/``stop()``.

    :meth:`call` runs one of :data:`REMOTE_METHODS` in the child; each is also an attribute
    (``emu.state()`` is ``emu.call("state")``).
    """

    what = "UR emulator process"

    def __init__(
        self,
        cfg: Config,
        host: str,
        *,
        generation: str | None = None,
        scenario: str = "static",
        seed: int = 0,
        time_scale: float = 1.0,
        allow_remote: bool = False,
        noise: bool = True,
        start_timeout_s: float = 30.0,
    ) -> None:
        if not isinstance(cfg, Config):
            raise ValueError(f"UrEmulatorProcess needs a powersteer.config.Config, got {type(cfg).__name__}")
        super().__init__(start_timeout_s)
        self.cfg = cfg
        self.host = host
        self.generation = generation
        self._args = (cfg.model_dump_json(), host, generation, scenario, int(seed), float(time_scale),
                      bool(allow_remote), bool(noise))

    def _child(self) -> tuple:
        return _child_main, self._args, f"ur-emulator-{self.host}"

    def _label(self) -> str:
        return f"{self.what} on {self.host}"

    def __getattr__(self, name: str) -> Any:
        if name in REMOTE_METHODS:
            return lambda *a, **kw: self.call(name, *a, **kw)
        raise AttributeError(name)
