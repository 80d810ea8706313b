"""Sensor models of the twin: wrist F/T (Robotiq FT-150), probe 3-axis (Variense FSE103), 1-axis load cell.

Sign convention, the same for every sensor: a sensor reads the wrench that the part *distal* to
it (toward the probe tip) exerts on the part proximal to it (toward the flange), expressed in the
sensor's frame, torques about the sensor's origin. Hence

* at rest the un-zeroed wrist sensor reads the tool's weight, ``f = m · sensor_R_base @ [0, 0, -g]``,
  ``τ = c × f`` (SPEC §3.3), and a hand pushing the tool with force F adds +F;
* in contact the probe sensor reads (after zeroing) the force the patient exerts on the probe,
  so in the base frame the controller's contact compensation is ``F_hand = F_wrist − F_probe``
  (SPEC §3.5);
* the load cell's axis is its frame's z; pushing the probe into the patient is *compression*
  (−z along that axis) and raises a healthy cell's output voltage.

Every model samples on its own clock, delivers a sample ``latency_s`` after it was taken, and draws
noise from its own seeded ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from powersteer.core.types import ProbeSample, WrenchSample
from powersteer.twin.params import (
    CableDragParams,
    CompliantHousingParams,
    LoadCellModelParams,
    ProbeSensorModelParams,
    WristSensorModelParams,
)

__all__ = [
    "SensorDrift", "make_drift", "LoadCellModel", "LoadCellSample", "ProbeSensorModel", "SampleClock",
    "WristSensorModel", "housing_of_day",
]


@dataclass(slots=True)
class LoadCellSample:
    """One reading of the 1-axis load cell through the ADC."""

    t: float          # time of arrival, s
    seq: int
    counts: int       # ADC output
    volts: float      # counts * vref / 2**bits
    force_n: float    # naive healthy-cell conversion (volts - healthy rest) / sensitivity, compression > 0


class SampleClock:
    """Sample instants k / rate (k = 0, 1, ...); ``due(t)`` is true once per instant reached."""

    __slots__ = ("period", "next_t", "k")

    def __init__(self, rate_hz: float):
        self.period = 1.0 / rate_hz
        self.k = 0
        self.next_t = 0.0

    def due(self, t: float) -> bool:
        if t + 1e-9 >= self.next_t:
            self.k += 1
            self.next_t = self.k * self.period
            return True
        return False


class _Delayed:
    """Samples in flight: released once their arrival time has passed. At most the samples of
    ``latency + buffer_s`` at ``rate_hz`` (plus one) are held: a reader that does not poll for longer loses the
    oldest, as a device's own buffer overflows; one that never polls (the load cell of a run with another probe
    sensor) holds memory bounded."""

    def __init__(self, latency_s: float, rate_hz: float, buffer_s: float):
        self.latency = latency_s
        self.queue: deque = deque(maxlen=int(math.ceil((latency_s + buffer_s) * rate_hz)) + 1)
        self.seq = 0

    def push(self, t_sample: float, make) -> None:
        self.queue.append((t_sample + self.latency, self.seq, make))
        self.seq += 1

    def pop(self, now: float) -> list:
        out = []
        q = self.queue
        while q and q[0][0] <= now + 1e-9:
            t, seq, make = q.popleft()
            out.append(make(t, seq))
        return out




class SensorDrift:
    """A sensor's zero drift (issue 19): ``A (1 - exp(-t / tau))`` from power-on (t = 0) plus a random walk whose
    increment over a sample interval dt is ``sigma_rw sqrt(dt) N(0, 1)`` per axis, drawn from its own generator (one
    draw of ``dim`` normals per sample: deterministic for a seed, the noise streams untouched)."""

    __slots__ = ("amp", "tau", "sigma", "rng", "walk", "t_last", "value")

    def __init__(self, amplitude, tau_s: float, random_walk_per_sqrt_s, rng: np.random.Generator):  # noqa: ANN001
        self.amp = np.asarray(amplitude, dtype=float)
        self.tau = float(tau_s)
        self.sigma = np.asarray(random_walk_per_sqrt_s, dtype=float)
        self.rng = rng
        self.walk = np.zeros_like(self.amp)
        self.t_last = 0.0
        #: the drift at the last sample (added to the raw reading), sensor frame
        self.value = np.zeros_like(self.amp)

    def at(self, t: float) -> np.ndarray:
        """Advance to sample time ``t`` (non-decreasing) and return the drift there."""
        dt = t - self.t_last
        if dt > 0.0:
            self.walk = self.walk + self.sigma * (math.sqrt(dt) * self.rng.standard_normal(self.amp.shape[0]))
            self.t_last = t
        self.value = self.amp * (1.0 - math.exp(-t / self.tau)) + self.walk
        return self.value


def make_drift(cfg, on_in_scenario: bool, rng: np.random.Generator) -> SensorDrift | None:  # noqa: ANN001
    """The drift of a sensor from its ``drift`` section (``mode``: "scenario" follows ``on_in_scenario``), or None."""
    on = cfg.mode == "on" or (cfg.mode == "scenario" and on_in_scenario)
    if not on:
        return None
    amp = getattr(cfg, "warmup_amplitude", None)
    if amp is None:
        amp = cfg.warmup_amplitude_n
    return SensorDrift(amp, cfg.warmup_tau_s, cfg.random_walk_per_sqrt_s, rng)


class WristSensorModel:
    """6-axis wrist sensor: truth + cable drag + bias + white noise, zero offset, quantisation."""

    def __init__(self, cfg: WristSensorModelParams, rate_hz: float, rng: np.random.Generator, buffer_s: float):
        self.clock = SampleClock(rate_hz)
        self.out = _Delayed(cfg.latency_s, rate_hz, buffer_s)
        self.rng = rng
        self.sigma = np.asarray(cfg.noise_std, dtype=float)
        self.bias = np.asarray(cfg.bias, dtype=float)
        res = np.array([cfg.force_resolution_n] * 3 + [cfg.torque_resolution_nm] * 3)
        self._quantised = bool(np.all(res > 0))
        self._partly = bool(np.any(res > 0)) and not self._quantised
        self.res = np.where(res > 0, res, 1.0)
        self._res_mask = res > 0
        self.cable: CableDragParams = cfg.cable
        self.offset = np.zeros(6)     # software zero (Robotiq "SET ZRO" copies the current reading)
        self.last_raw = np.zeros(6)   # newest reading before the software zero
        self.noise_enabled = True
        #: the zero drift (issue 19; set by the twin), None: none
        self.drift: SensorDrift | None = None

    def cable_wrench(
        self, base_R_sensor: np.ndarray, sensor_p_lever: np.ndarray, q6_from_home: float
    ) -> np.ndarray:
        """Pose-dependent cable drag in the sensor frame (zero when disabled)."""
        c = self.cable
        if not c.enabled:
            return np.zeros(6)
        f = base_R_sensor.T @ np.asarray(c.force_base_n, dtype=float)
        tau = np.cross(sensor_p_lever, f)
        tau[2] += -c.torsion_nm_per_rad * q6_from_home
        return np.concatenate((f, tau))

    def sample(self, t: float, wrench_true_sensor: np.ndarray) -> None:
        raw = wrench_true_sensor + self.bias
        if self.drift is not None:
            raw = raw + self.drift.at(t)
        if self.noise_enabled:
            raw = raw + self.sigma * self.rng.standard_normal(6)
        self.last_raw = raw
        value = raw - self.offset
        if self._quantised:
            value = np.round(value / self.res) * self.res
        elif self._partly:
            value = np.where(self._res_mask, np.round(value / self.res) * self.res, value)
        self.out.push(t, lambda ta, seq, v=value: WrenchSample(t=ta, seq=seq, wrench_sensor=v))

    def zero(self) -> None:
        self.offset = self.last_raw.copy()

    def zero_error(self) -> np.ndarray:
        """What the output reads with no true wrench, noise aside (the truth of its bias): the configured bias plus
        the drift at the last sample minus the software zero, sensor frame."""
        e = self.bias - self.offset
        return e + self.drift.value if self.drift is not None else e

    def poll(self, now: float) -> list[WrenchSample]:
        return self.out.pop(now)


def housing_of_day(cc: CompliantHousingParams) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Gain matrix, play widths (N), creep time constant (s) and preload (N) of the compliant housing
    on day ``cc.day``: day 0 is the configured housing; a later day re-seats it (SPEC §4: the
    characterisation drifted after the probe was handled), drawn from the ``day_*`` spreads."""
    G = np.asarray(cc.gain_matrix, dtype=float)
    play = np.asarray(cc.play_n, dtype=float)
    tau = float(cc.creep_tau_s)
    preload = np.zeros(3)
    if cc.day > 0:
        rng = np.random.default_rng([cc.drift_seed, cc.day])
        G = G + cc.day_gain_std * rng.standard_normal((3, 3))
        play = play * np.exp(cc.day_play_log_std * rng.standard_normal(3))
        tau *= math.exp(cc.day_creep_log_std * float(rng.standard_normal()))
        preload = cc.day_preload_std_n * rng.standard_normal(3)
    return G, play, tau, preload


class ProbeSensorModel:
    """3-axis probe sensor; 'healthy' or 'compliant' (hysteretic, cross-coupled housing, seed Fig. 6)."""

    def __init__(self, cfg: ProbeSensorModelParams, rate_hz: float, rng: np.random.Generator, buffer_s: float):
        self.clock = SampleClock(rate_hz)
        self.dt = 1.0 / rate_hz
        self.out = _Delayed(cfg.latency_s, rate_hz, buffer_s)
        self.rng = rng
        self.cfg = cfg
        self.sigma = np.asarray(cfg.noise_std_n, dtype=float)
        self.bias = np.asarray(cfg.bias_n, dtype=float)
        self.offset = np.zeros(3)
        self.last_raw = np.zeros(3)
        self.noise_enabled = True
        cc = cfg.compliant
        self.G, self.play, creep_tau, self.preload = housing_of_day(cc)
        self.sat = cc.saturation_n
        self.creep_alpha = self.dt / (creep_tau + self.dt)
        self._creep = None
        self._play_state = np.zeros(3)
        #: the zero drift (issue 19; set by the twin), None: none
        self.drift: SensorDrift | None = None

    def housing(self, f: np.ndarray) -> np.ndarray:
        """The compliant housing's transfer of the true force (sensor frame) to the sensing element."""
        if self._creep is None:
            self._creep = f.copy()
            self._play_state = f.copy()
        self._creep = self._creep + self.creep_alpha * (f - self._creep)
        h = 0.5 * self.play
        self._play_state = np.clip(self._play_state, self._creep - h, self._creep + h)
        y = self.G @ (self._play_state + self.preload)
        return self.sat * np.tanh(y / self.sat)

    def sample(self, t: float, force_true_sensor: np.ndarray) -> None:
        f = force_true_sensor
        if self.cfg.mode == "compliant":
            f = self.housing(f)
        raw = f + self.bias
        if self.drift is not None:
            raw = raw + self.drift.at(t)
        if self.noise_enabled:
            raw = raw + self.sigma * self.rng.standard_normal(3)
        self.last_raw = raw
        value = (raw - self.offset).astype(np.float32).astype(np.float64)  # the FSE103 sends float32
        self.out.push(t, lambda ta, seq, v=value: ProbeSample(t=ta, seq=seq, force_sensor=v))

    def zero(self) -> None:
        self.offset = self.last_raw.copy()

    def zero_error(self) -> np.ndarray:
        """What the output reads with no true force, noise aside (healthy mode): bias + drift - software zero."""
        e = self.bias - self.offset
        return e + self.drift.value if self.drift is not None else e

    def poll(self, now: float) -> list[ProbeSample]:
        return self.out.pop(now)


class LoadCellModel:
    """1-axis load cell → amplifier → 10-bit ADC; 'saturated' reproduces the seed's broken cell (SPEC §2)."""

    def __init__(self, cfg: LoadCellModelParams, rng: np.random.Generator, buffer_s: float):
        self.clock = SampleClock(cfg.rate_hz)
        self.out = _Delayed(cfg.latency_s, cfg.rate_hz, buffer_s)
        self.rng = rng
        self.cfg = cfg
        self.levels = 2**cfg.adc_bits
        self.lsb_v = cfg.vref_v / self.levels
        self.noise_enabled = True
        self.preload_n = 0.0  # compression at the home pose, where the seed found the cell stuck

    def set_preload(self, compression_n: float) -> None:
        """The saturated cell responds to load changes from the state it was found in (at home)."""
        self.preload_n = float(compression_n)

    def volts(self, compression_n: float) -> float:
        c = self.cfg
        if c.mode == "saturated":
            dv = c.sensitivity_v_per_n * (compression_n - self.preload_n)
            dv = min(max(dv, -c.saturated_tension_drop_v), c.saturated_compression_headroom_v)
            v = c.saturated_rest_v + dv
        else:
            v = c.healthy_rest_v + c.sensitivity_v_per_n * compression_n
        if self.noise_enabled and c.noise_std_v > 0:
            v += c.noise_std_v * float(self.rng.standard_normal())
        return v

    def counts(self, v: float) -> int:
        return int(min(max(math.floor(v / self.cfg.vref_v * self.levels), 0), self.levels - 1))

    def sample(self, t: float, compression_n: float) -> None:
        n = self.counts(self.volts(compression_n))
        v = n * self.lsb_v
        f = (v - self.cfg.healthy_rest_v) / self.cfg.sensitivity_v_per_n
        self.out.push(
            t, lambda ta, seq, n=n, v=v, f=f: LoadCellSample(t=ta, seq=seq, counts=n, volts=v, force_n=f)
        )

    def poll(self, now: float) -> list[LoadCellSample]:
        return self.out.pop(now)
