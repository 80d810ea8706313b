"""Per-cycle cost of the full controller beside a library-built reference pipeline, same run.

The schedule is the product's: 500 Hz control, a 100 Hz wrist sample every 5th cycle, a 50 Hz probe
sample every 10th, noisy data, the robot at a slowly rotating pose. Both pipelines do the same work per
cycle: input checks (finite values, stale samples), rotation into the base frame, gravity compensation,
three filters (hand force, hand torque, probe force) predicted every cycle and updated on arrival,
contact compensation of force and moment, the hand wrench at the grip point, the deadband law, the twist
at the TCP, the contact half-space, the probe-force limit, the workspace braking curve, speed caps and
the slew limit.

* ``powersteer``: ``powersteer.core.controller.Controller`` with the default (seed) configuration.
* reference: ``filterpy.kalman.KalmanFilter`` (the seed's 9-state filter, predicted every cycle) for
  each channel, a 5th-order Butterworth prefilter on the force by a per-sample
  ``scipy.signal.sosfilt(..., zi=...)`` call, and the rest in plain numpy.

Prints ``median_us``, ``p90_us``, ``reference_median_us``, ``reference_p90_us``, ``speedup``
(reference median / powersteer median). Targets: median <= 25 us, speedup >= 4.

Run: python benchmarks/controller_cycle.py [--cycles N] [--json]
"""

from __future__ import annotations

import argparse
import gc
import json
import time

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.signal import butter, sosfilt

from powersteer.config import Config
from powersteer.core.controller import Controller
from powersteer.core.filters import ca_transition9, fd_measurement_cov, white_jerk_q9
from powersteer.core.frames import rotvec_to_matrix
from powersteer.core.types import ProbeSample, RobotState, WrenchSample

DT = 0.002
BLOCK = 2000  # cycles per alternation block (4 s of control)


def make_inputs(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    wrist = rng.normal(0, [0.3, 0.3, 0.08, 0.03, 0.03, 0.03], size=(n, 6)) + [3.0, -2.0, 1.0, 0.1, 0, 0]
    probe = rng.normal(0, 0.05, size=(n, 3))
    poses = []
    for k in range(n):
        a = 0.2 * np.sin(2 * np.pi * 0.1 * k * DT)
        poses.append(np.array([0.1, -0.45, 0.35, np.pi, a, 0.0]))
    return wrist, probe, poses


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product; ``np.cross`` itself costs ~10 µs per call, which would flatter us."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


class Reference:
    """The same pipeline from library calls: filterpy KFs, per-sample sosfilt, numpy elsewhere."""

    def __init__(self, cfg: Config, ctl: Controller):
        self.cfg = cfg
        self.tcp_R_wrist = ctl.wrist_mount.tcp_R_sensor
        self.tcp_R_probe = ctl.probe_mount.tcp_R_sensor
        self.m = cfg.gravity.mass_kg
        self.c = np.array(cfg.gravity.com_m)
        self.g = cfg.gravity.g_mps2
        h = 1.0 / cfg.sensors.wrist_rate_hz
        self.kfs = []
        for ch, rate in (("wrist_force", cfg.sensors.wrist_rate_hz), ("wrist_torque", cfg.sensors.wrist_rate_hz),
                         ("probe_force", cfg.sensors.probe_rate_hz)):
            cc = getattr(cfg.filter, ch)
            kf = KalmanFilter(dim_x=9, dim_z=9)
            kf.F = ca_transition9(DT)
            kf.Q = white_jerk_q9(DT, np.array(cc.jerk_psd))
            kf.H = np.eye(9)
            R = np.zeros((9, 9))
            hh = 1.0 / rate
            for i, s in enumerate(cc.measurement_std):
                Ri = fd_measurement_cov(s, hh, hh, cc.derivative_r_scale)
                idx = [i, 3 + i, 6 + i]
                R[np.ix_(idx, idx)] = Ri
            kf.R = R
            kf.P *= 1.0
            self.kfs.append([kf, [], hh])
        self.sos = butter(cfg.filter.butterworth.order, cfg.filter.butterworth.cutoff_hz, fs=1 / h, output="sos")
        self.zi = np.zeros((self.sos.shape[0], 2, 3))
        d = cfg.law.deadband
        self.alpha = np.array(d.alpha_lin + d.alpha_ang)
        self.eta = np.array(d.eta_force_n + d.eta_torque_nm)
        self.vmax = cfg.safety.max_linear_speed_mps
        self.wmax = cfg.safety.max_angular_speed_rps
        self.dv = cfg.safety.max_linear_accel_mps2 * DT
        self.dw = cfg.safety.max_angular_accel_rps2 * DT
        self.last = np.zeros(6)
        fr = cfg.frames
        self.grip = np.array(fr.grip_point_tcp_m)
        self.sensor_to_grip = self.grip - np.array(fr.wrist_origin_tcp_m)
        self.sensor_to_tcp = -np.array(fr.wrist_origin_tcp_m)
        self.engage = cfg.fixture.engage_force_n
        self.normal = np.array(cfg.fixture.surface_normal_base) / np.linalg.norm(cfg.fixture.surface_normal_base)
        self.ws_lo = np.array(cfg.safety.workspace_min_m)
        self.ws_hi = np.array(cfg.safety.workspace_max_m)
        self.two_ab = 2.0 * cfg.safety.max_linear_accel_mps2 / np.sqrt(3.0)

    def _kf_update(self, i, z):
        kf, hist, h = self.kfs[i]
        hist.append(z)
        if len(hist) > 3:
            hist.pop(0)
        if len(hist) == 3:
            d1 = (hist[2] - hist[1]) / h
            d2 = (hist[2] - 2 * hist[1] + hist[0]) / h**2
            kf.update(np.concatenate([hist[2], d1, d2]))
        else:
            kf.x[:3, 0] = z

    def update(self, t, pose, twist, wrist, t_wrist, probe, t_probe):
        # input checks: finite values, fresh samples
        cfg = self.cfg.safety
        ok = (np.all(np.isfinite(pose)) and np.all(np.isfinite(twist))
              and (wrist is None or np.all(np.isfinite(wrist)))
              and (probe is None or np.all(np.isfinite(probe))))
        fault = (not ok) or t - t_wrist > cfg.wrist_stale_s
        probe_ok = t - t_probe <= cfg.probe_stale_s
        for kf, _, _ in self.kfs:
            kf.predict()
        base_R_tcp = rotvec_to_matrix(pose[3:])
        if probe is not None:
            self._kf_update(2, base_R_tcp @ self.tcp_R_probe @ probe)
        p_base = self.kfs[2][0].x[:3, 0] if probe_ok else np.zeros(3)
        if wrist is not None:
            R = base_R_tcp @ self.tcp_R_wrist
            gs = R.T @ np.array([0.0, 0.0, -self.g])
            grav = np.concatenate([self.m * gs, _cross(self.c, self.m * gs)])
            hand = wrist - grav
            f, self.zi[..., 0:3] = sosfilt(self.sos, hand[None, :3], axis=0, zi=self.zi[..., 0:3])
            fb = R @ f[0] - p_base                                   # contact compensation
            tb = R @ hand[3:] - _cross(base_R_tcp @ self.sensor_to_tcp, p_base)
            self._kf_update(0, fb)
            self._kf_update(1, tb)
        f = self.kfs[0][0].x[:3, 0]
        tau = self.kfs[1][0].x[:3, 0] - _cross(base_R_tcp @ self.sensor_to_grip, f)   # about the grip
        hand = np.concatenate([f, tau])
        mag = np.abs(hand)
        v = np.where(mag > self.eta, np.sign(hand) * self.alpha * (mag - self.eta), 0.0)
        v[:3] += _cross(v[3:], -(base_R_tcp @ self.grip))             # twist at the TCP
        pn = np.linalg.norm(p_base)
        if probe_ok and pn >= self.engage:                            # contact half-space
            vn = v[:3] @ self.normal
            if vn > 0:
                v[:3] -= vn * self.normal
        if probe_ok and pn >= cfg.probe_force_limit_n:                # no motion into the patient
            n = p_base / pn
            vn = v[:3] @ n
            if vn < 0:
                v[:3] -= vn * n
        d_hi = np.maximum(self.ws_hi - pose[:3], 0.0)                 # workspace braking curve
        d_lo = np.maximum(pose[:3] - self.ws_lo, 0.0)
        v[:3] = np.minimum(np.maximum(v[:3], -np.sqrt(self.two_ab * d_lo)), np.sqrt(self.two_ab * d_hi))
        s = np.linalg.norm(v[:3])
        if s > self.vmax:
            v[:3] *= self.vmax / s
        s = np.linalg.norm(v[3:])
        if s > self.wmax:
            v[3:] *= self.wmax / s
        dv = v - self.last
        n = np.linalg.norm(dv[:3])
        if n > self.dv:
            dv[:3] *= self.dv / n
        n = np.linalg.norm(dv[3:])
        if n > self.dw:
            dv[3:] *= self.dw / n
        self.last = np.zeros(6) if fault else self.last + dv
        return self.last


def bench(cycles: int) -> dict:
    cfg = Config()
    wrist, probe, poses = make_inputs(cycles)
    ctl = Controller(cfg.controller_params())
    ctl.arm()
    ref = Reference(cfg, ctl)
    clock = time.perf_counter_ns
    ours, theirs = [], []
    ws = ps = None
    tw_last = tp_last = 0.0
    zeros6 = np.zeros(6)
    states = [RobotState((k + 1) * DT, poses[k], np.zeros(6)) for k in range(cycles)]
    # The two pipelines run in alternating blocks over the same input sequence, so both see the same
    # machine conditions without thrashing each other's caches every cycle. As timeit does, the cyclic
    # garbage collector is off while timing (it would otherwise charge one pipeline for the other's
    # garbage) and runs between blocks.
    gc_was_enabled = gc.isenabled()
    gc.disable()
    for b0 in range(0, cycles, BLOCK):
        gc.collect()
        for k in range(b0, min(b0 + BLOCK, cycles)):
            t = (k + 1) * DT
            if k % 5 == 0:
                ws = WrenchSample(t, k, wrist[k])
            if k % 10 == 0:
                ps = ProbeSample(t, k, probe[k])
            t0 = clock()
            ctl.update(t, states[k], ws, ps)
            ours.append(clock() - t0)
        for k in range(b0, min(b0 + BLOCK, cycles)):
            t = (k + 1) * DT
            w = wrist[k] if k % 5 == 0 else None
            p = probe[k] if k % 10 == 0 else None
            if w is not None:
                tw_last = t
            if p is not None:
                tp_last = t
            t0 = clock()
            ref.update(t, poses[k], zeros6, w, tw_last, p, tp_last)
            theirs.append(clock() - t0)
    if gc_was_enabled:
        gc.enable()
    o = np.array(ours[1000:]) / 1e3
    r = np.array(theirs[1000:]) / 1e3
    med, ref_med = float(np.median(o)), float(np.median(r))
    return {
        "cycles": cycles,
        "median_us": round(med, 2),
        "p90_us": round(float(np.percentile(o, 90)), 2),
        "reference_median_us": round(ref_med, 2),
        "reference_p90_us": round(float(np.percentile(r, 90)), 2),
        "speedup": round(ref_med / med, 2),
        "target_median_us": 25.0,
        "target_speedup": 4.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=21000, help="control cycles (the first 1000 are warm-up)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()
    res = bench(args.cycles)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:>22}: {v}")


if __name__ == "__main__":
    main()
