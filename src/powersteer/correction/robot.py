"""Paired probe data on real (or emulated) hardware: ``powersteer collect probe-pairs --robot HOST``.

As in the seed (SPEC §4): the robot holds still, both sensors are zeroed hands off, then the operator presses the
probe's tip in varied directions with the hand off the tool, so that the wrist sensor feels the probe's force
alone and is the reference. The session is ``powersteer run``'s (its hardware driver,
:class:`~powersteer.hardware.RunSession`, passed in as ``run_session`` by the command: device checks, the
Robotiq's own zero, the controller's rebias with its stillness check) as a dry run — every speedL is a zero twist,
so the robot holds its pose and its watchdog stays fed however the probe is pushed. A wrapper around the session's
world keeps every wrist and probe sample and robot pose that arrives after arming; the session stops once
``samples`` probe samples are in. Each pair is then

* ``reading_sensor``: the probe reading minus the rebias offset (what the controller sees);
* ``reference_sensor``: the wrist force, zeroed and gravity-compensated at its pose (the controller's
  own offsets and gravity model), interpolated linearly to the probe sample's arrival time (the wrist
  streams at twice the probe's rate; the nearest sample would be up to 5 ms off) and rotated into the
  probe frame through the mount rotations at the robot's pose (``frames.*``);
* ``truth_sensor``: NaN (no physics on hardware).
"""

from __future__ import annotations

import bisect
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from powersteer.config import Config
from powersteer.core.frames import rotvec_to_matrix
from powersteer.correction.data import ProbePairs

__all__ = ["PairRecorder", "collect_on_robot", "pairs_from_samples"]


class PairRecorder:
    """The loop's world, passed through, keeping what arrives once the session is armed.

    ``wrist``: (t, wrench_sensor raw (6,)); ``probe``: (t, force_sensor raw (3,)); ``poses``: (t, tcp_pose
    (6,)). When ``want`` probe samples are in, the session is asked to stop (``progress(k, want)`` every
    500 samples)."""

    def __init__(self, world: Any, session: Any, want: int, progress=None) -> None:  # noqa: ANN001
        self._w = world
        self._s = session
        self.want = int(want)
        self.progress = progress
        self.wrist: list[tuple[float, np.ndarray]] = []
        self.probe: list[tuple[float, np.ndarray]] = []
        self.poses: list[tuple[float, np.ndarray]] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._w, name)

    def _on(self) -> bool:
        return self._s.t_armed is not None

    def robot_state(self) -> Any:
        st = self._w.robot_state()
        if self._on() and st is not None:
            self.poses.append((float(st.t), np.array(st.tcp_pose, dtype=float)))
        return st

    def poll_wrist(self) -> list:
        out = self._w.poll_wrist()
        if self._on():
            self.wrist.extend((float(s.t), np.array(s.wrench_sensor, dtype=float)) for s in out)
        return out

    def poll_probe(self) -> list:
        out = self._w.poll_probe()
        if self._on() and len(self.probe) < self.want:
            for s in out:
                self.probe.append((float(s.t), np.array(s.force_sensor, dtype=float)))
                k = len(self.probe)
                if self.progress is not None and k % 500 == 0:
                    self.progress(k, self.want)
            if len(self.probe) >= self.want:
                self._s.request_stop()
        return out


def pairs_from_samples(controller: Any, wrist: list, probe: list, poses: list, meta: dict[str, Any]) -> ProbePairs:
    """Pairs from raw samples with ``controller``'s offsets, gravity model and mounts (see the module docstring).

    Non-finite samples are dropped; probe samples outside the span of the wrist samples get a NaN reference."""
    wrist = [(t, w) for t, w in wrist if np.all(np.isfinite(w))]
    probe = [(t, p) for t, p in probe if np.all(np.isfinite(p))]
    if not probe:
        raise ValueError("no probe samples were recorded after arming: is the probe sensor streaming?")
    if not wrist or not poses:
        raise ValueError("no wrist samples or robot states were recorded after arming")
    pose_t = [t for t, _ in poses]

    def pose_at(t: float) -> np.ndarray:
        i = min(max(bisect.bisect_left(pose_t, t), 0), len(poses) - 1)
        return poses[i][1]

    # the wrist force, zeroed and gravity-compensated, in the base frame
    tw = np.array([t for t, _ in wrist])
    fw = np.empty((len(wrist), 3))
    for i, (t, w) in enumerate(wrist):
        base_R_tcp = rotvec_to_matrix(pose_at(t)[3:6])
        R = controller.wrist_mount.base_R_sensor(base_R_tcp)
        hand = controller.gravity.compensate(w - controller.wrist_offset, R)
        fw[i] = R @ hand[:3]
    tp = np.array([t for t, _ in probe])
    Y = np.array([p for _, p in probe]) - controller.probe_offset
    ref = np.full((tp.size, 3), np.nan)
    inside = (tp >= tw[0]) & (tp <= tw[-1])
    for a in range(3):
        ref[inside, a] = np.interp(tp[inside], tw, fw[:, a])
    for i in np.nonzero(inside)[0]:
        R_probe = controller.probe_mount.base_R_sensor(rotvec_to_matrix(pose_at(tp[i])[3:6]))
        ref[i] = R_probe.T @ ref[i]
    meta = {**meta, "samples": int(tp.size)}
    return ProbePairs(tp - tp[0], Y, np.full_like(Y, np.nan), ref, meta)


def collect_on_robot(cfg: Config, robot_host: str, *, run_session: Any, wrist: str | None = None,
                     probe: str = "variense", samples: int | None = None, day: int = 0,
                     out_dir: str | Path | None = None, stream: TextIO | None = None, progress=None,  # noqa: ANN001
                     on_session=None, session_kw: dict[str, Any] | None = None,  # noqa: ANN001
                     ) -> tuple[ProbePairs | None, Any]:
    """Record ``samples`` pairs on the robot at ``robot_host`` (see the module docstring).

    ``run_session``: the run session's hardware driver class (:class:`powersteer.hardware.RunSession`), called as
    ``run_session(cfg, robot_host, wrist=..., probe=..., ...)``. ``on_session(session)`` is called before the
    session runs (e.g. to route Ctrl-C to its ``request_stop``). Returns the pairs (None when the session ended
    before arming: its ``exit_reason`` says why) and the session (its messages, exit code and log under
    ``out_dir``)."""
    if probe == "none":
        raise ValueError("collect probe-pairs needs the probe sensor: --probe none records nothing to correct")
    n_want = int(samples if samples is not None else cfg.probe_correction.collect.samples)
    if n_want < 1:
        raise ValueError(f"samples must be positive, got {n_want}")
    box: dict[str, PairRecorder] = {}

    def wrap(world: Any, session: Any) -> PairRecorder:
        box["rec"] = PairRecorder(world, session, n_want, progress)
        return box["rec"]

    kw = dict(session_kw or {})
    s = run_session(cfg, robot_host, wrist=wrist, probe=probe, out_dir=out_dir, dry_run=True, plots=False,
                   stream=stream, label="probe-pairs", wrap_world=wrap, **kw)
    s.say("probe pairs: the robot holds still (dry run: zero speedL). Once armed, press the probe's tip in "
          f"varied directions with the hand OFF the tool (the wrist sensor is the reference) until {n_want} "
          "pairs are in; Ctrl-C ends early")
    if on_session is not None:
        on_session(s)
    s.run()
    rec = box.get("rec")
    if rec is None or s.controller is None or s.t_armed is None or not rec.probe:
        return None, s
    meta = {"source": "robot", "day": int(day), "robot": robot_host, "wrist": s.wrist_spec, "probe": s.probe_spec,
            "probe_rate_hz": cfg.sensors.probe_rate_hz, "requested": n_want,
            "reference": "wrist sensor, hand off the tool, interpolated to the probe sample's arrival"}
    return pairs_from_samples(s.controller, rec.wrist, rec.probe, rec.poses, meta), s
