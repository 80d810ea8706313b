"""A force-scheduled low-pass with latency-compensating lead, on a 3-vector.

The hand-guiding loop has two regimes that want opposite filters: at rest (hands off, or holding
still inside the law's deadband) the force signal is sensor noise, and every bit of smoothing is
welcome; while the hand pushes, the signal is far above the noise and every millisecond of delay
makes the arm feel heavier and can destabilise a stiff grip (Keemink et al. 2018, literature.md
§5). The 1€ filter (literature.md §2) schedules its cut-off on the signal's rate of change, which
for a force sensor is dominated by noise at rest (a 0.3 N σ sensor at 100 Hz has a rate noise of
tens of N/s). This filter schedules on the force *magnitude* instead, and adds the sensor's known
transport delay back as prediction:

    y_k   = y_{k−1} + a(schedule_cutoff) · (z_k − y_{k−1})      (a lightly smoothed copy, for the schedule)
    m_k   = max(|y_k|, |x̂_{k−1}|)                    (the larger: a release is tracked at full speed)
    w_k   = clip((m_k − threshold) / span, 0, 1)
    fc_k  = min_cutoff + (max_cutoff − min_cutoff) · w_k
    g_k   = max(a(fc_k), 1 / k)                        a(fc) = 1 / (1 + 1 / (2π fc T))
    x̂_k   = x̂_{k−1} + g_k · (z_k − x̂_{k−1})
    ṙ_k   = ṙ_{k−1} + a(rate_cutoff) · ((x̂_k − x̂_{k−1}) / T − ṙ_{k−1})
    value = x̂_k + ṙ_k · (τ + lead)

with T the time since the previous measurement (the sum of the predicted ``dt``; the nominal
sensor period if nothing was predicted), ``a`` the 1€ filter's exponential-smoothing factor for a
first-order low-pass, k the number of measurements since the reset (this one included), and τ the
time predicted since the last measurement. The 1/k floor makes the first samples after a reset (a
rebias restarts the filters) their running mean, the best estimate of a constant, instead of
leaving the first sample's noise to decay at the 0.5 Hz rest cut-off. Between samples the
output moves along the smoothed rate (the control loop runs faster than the sensor); ``lead`` is
the sensor-to-host latency, so that the output estimates the force *now* rather than when it was
sampled (first-order prediction, exact for a ramp). The threshold sits above the law's deadband:
forces the law ignores are smoothed hardest. The schedule reads a lightly smoothed copy of the
measurement rather than the raw one, so that the noise alone (|z| of a 0.3 N-per-axis sensor reaches
1.3 N) does not open the cut-off and the threshold can sit close to the deadband, where a slow
estimate would let the arm overshoot a gentle approach. The first measurement sets x̂ = y = z and
ṙ = 0 (k = 1).

With ``interpolate`` the output is continuous at the measurement instants: a measurement moves the
predicted line x̂ + ṙ·(τ + lead) at once, and the output would step by that much while the control
loop runs at several times the sensor rate (a 100 Hz staircase in the velocity command, which the
safety supervisor's acceleration cap then clips cycle after cycle). Instead the step c (the output
just before the update minus the new line at τ = 0) is faded out linearly over the interval T that
the update closed (the sensor period):

    value = x̂_k + ṙ_k · (τ + lead) + c · max(0, 1 − τ / T)

i.e. first-order hold of the corrections. It changes nothing in the steady state of a ramp (the old
and new lines coincide, c = 0), delays a step's correction by T/2 on average, and leaves x̂, ṙ and
the schedule untouched.
"""

from __future__ import annotations

import math

import numpy as np

from powersteer.core.filters.base import StreamFilter, check_measurement, smoothing_factor
from powersteer.core.registry import register
from powersteer.core.schema import F, Section

__all__ = ["ScheduledLead", "ScheduledChannelParams", "ScheduledParams"]


class ScheduledChannelParams(Section):
    threshold: float = F(0.6, "schedule input magnitude (N; N·m on the torque channel) below which the cut-off "
                         "is min_cutoff_hz: above the 5 Hz-smoothed noise (max ~0.35 N), below the law's 0.95 N "
                         "deadband; a 10 N palpation then holds 10.5 N (1.5 N: 12.8 N; tuned on the twin)", ge=0.0)
    span: float = F(1.0, "the cut-off reaches max_cutoff_hz at threshold + span (N; N·m on the torque channel); "
                    "1.0 N (tuned on the twin, docs/bench)", gt=0.0)
    lead_s: float = F(0.025, "prediction lead: the sensor-to-host latency (the FT-150 stream's 8.3 ms on the "
                      "wire plus the URCap relay, protocols.md §2.2; ~10 ms) plus most of the 15 Hz low-pass's "
                      "own 10.6 ms delay; 25 ms tuned on the twin (docs/bench)", ge=0.0, le=0.1)
    interpolate: bool = F(False, "fade each sample's correction in over one sensor period instead of stepping "
                          "the output (core/filters/scheduled.py): the 500 Hz command then has no 100 Hz "
                          "staircase for the acceleration cap to clip (circles on the twin: ~240 capped cycles -> "
                          "0, LDLJ -22.7 -> -21.1), but the hold's T/2 delay costs +1 ms lag and the stiff-grip "
                          "margin (stable to 4500 instead of 6000 N/m; docs/README.md): off by default")


class ScheduledParams(Section):
    min_cutoff_hz: float = F(0.5, "cut-off at rest: 0.5 Hz smooths 100 Hz white noise by ~8x in sigma "
                             "(first-order low-pass; tuned on the twin, docs/bench)", gt=0.0)
    max_cutoff_hz: float = F(15.0, "cut-off while the hand pushes: 15 Hz (a 10.6 ms delay, which the lead "
                             "predicts away) keeps the motion smooth; 50 Hz met the lag target with 3.5x the "
                             "velocity jitter (tuned on the twin, docs/bench)", gt=0.0)
    rate_cutoff_hz: float = F(3.0, "smoothing of the rate used for the lead: above the 0.5-2 Hz of hand "
                              "guiding (tuned on the twin, docs/bench)", gt=0.0)
    schedule_cutoff_hz: float = F(5.0, "smoothing of the measurement the schedule reads: a 5 Hz low-pass cuts "
                                  "0.3 N white noise at 100 Hz to ~0.11 N (tuned on the twin, docs/bench)", gt=0.0)
    wrist_force: ScheduledChannelParams = F(ScheduledChannelParams(), "hand force: thresholds in N")
    wrist_torque: ScheduledChannelParams = F(
        ScheduledChannelParams(threshold=0.11, span=0.18),
        "hand torque: the force channel's N scaled by the 0.18 m grip radius of law.deadband.alpha_ang (N·m)",
    )
    probe_force: ScheduledChannelParams = F(
        ScheduledChannelParams(threshold=1.0, span=1.0, lead_s=0.0, interpolate=False),
        "probe force: threshold above the probe's noise (~0.3 N max); no lead, so the estimate subtracted from "
        "each wrist sample (SPEC §3.5) is not pushed further ahead of that older sample; not interpolated (the "
        "contact compensation and the force limit use its newest estimate)",
    )


_INF = math.inf


class ScheduledLead(StreamFilter):
    """Streaming force-scheduled low-pass with lead (see the module docstring)."""

    __slots__ = ("min_cutoff_hz", "max_cutoff_hz", "rate_cutoff_hz", "schedule_cutoff_hz", "threshold", "span",
                 "lead_s", "interpolate", "_xh", "_yh", "_rh", "_tau", "_k", "_c", "_blend")
    kind = "scheduled"

    def __init__(
        self, nominal_period_s: float, *, min_cutoff_hz: float, max_cutoff_hz: float, rate_cutoff_hz: float,
        schedule_cutoff_hz: float, threshold: float, span: float, lead_s: float, interpolate: bool = False,
    ) -> None:
        super().__init__(nominal_period_s)
        for name, v in (("min_cutoff_hz", min_cutoff_hz), ("max_cutoff_hz", max_cutoff_hz),
                        ("rate_cutoff_hz", rate_cutoff_hz), ("schedule_cutoff_hz", schedule_cutoff_hz),
                        ("span", span)):
            if not 0.0 < v < _INF:
                raise ValueError(f"scheduled filter: {name} must be a positive finite number, got {v!r}")
        if max_cutoff_hz < min_cutoff_hz:
            raise ValueError(f"scheduled filter: max_cutoff_hz ({max_cutoff_hz}) must be >= min_cutoff_hz "
                             f"({min_cutoff_hz})")
        for name, v in (("threshold", threshold), ("lead_s", lead_s)):
            if not 0.0 <= v < _INF:
                raise ValueError(f"scheduled filter: {name} must be >= 0 and finite, got {v!r}")
        self.min_cutoff_hz = float(min_cutoff_hz)
        self.max_cutoff_hz = float(max_cutoff_hz)
        self.rate_cutoff_hz = float(rate_cutoff_hz)
        self.schedule_cutoff_hz = float(schedule_cutoff_hz)
        self.threshold = float(threshold)
        self.span = float(span)
        self.lead_s = float(lead_s)
        self.interpolate = bool(interpolate)
        self.reset()

    def reset(self, z0: np.ndarray | None = None) -> None:
        """Uninitialised (z0 None), or as if z0 had been the first measurement."""
        self._tau = 0.0
        self._rh = [0.0, 0.0, 0.0]
        self._c = [0.0, 0.0, 0.0]
        self._blend = 0.0   # 0: no correction being faded out
        if z0 is None:
            self._xh = [0.0, 0.0, 0.0]
            self._k = 0   # measurements since the reset; 0: uninitialised
        else:
            self._xh = list(check_measurement(z0)[1])
            self._k = 1
        self._yh = list(self._xh)

    def predict(self, dt: float) -> None:
        if not 0.0 < dt < _INF:
            raise self._bad_dt(dt)
        self._tau += dt

    def cutoff_hz(self, y: list[float] | np.ndarray) -> float:
        """The cut-off of an update whose smoothed schedule input is ``y`` (with the current estimate)."""
        x = self._xh
        m = max(math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]),
                math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]))
        w = (m - self.threshold) / self.span
        w = 0.0 if w < 0.0 else (1.0 if w > 1.0 else w)
        return self.min_cutoff_hz + (self.max_cutoff_hz - self.min_cutoff_hz) * w

    def update(self, z: np.ndarray) -> None:
        _, zl = check_measurement(z)
        old = self.value_list() if self.interpolate and self._k else None
        T = self._tau if self._tau > 0.0 else self.nominal_period_s
        self._tau = 0.0
        if self._k == 0:
            self._xh = zl
            self._yh = list(zl)
            self._rh = [0.0, 0.0, 0.0]
            self._k = 1
            return
        self._k += 1
        ay = smoothing_factor(self.schedule_cutoff_hz, T)
        yh = self._yh
        for i in range(3):
            yh[i] += ay * (zl[i] - yh[i])
        a = smoothing_factor(self.cutoff_hz(yh), T)
        if a * self._k < 1.0:
            a = 1.0 / self._k
        ar = smoothing_factor(self.rate_cutoff_hz, T)
        xh, rh = self._xh, self._rh
        for i in range(3):
            step = a * (zl[i] - xh[i])
            xh[i] += step
            rh[i] += ar * (step / T - rh[i])
        if old is not None:
            h = self.lead_s
            self._c = [old[0] - xh[0] - rh[0] * h, old[1] - xh[1] - rh[1] * h, old[2] - xh[2] - rh[2] * h]
            self._blend = T

    def value_list(self) -> list[float]:
        tau = self._tau
        h = tau + self.lead_s
        xh, rh = self._xh, self._rh
        if tau < self._blend:
            w = 1.0 - tau / self._blend
            c = self._c
            return [xh[0] + rh[0] * h + c[0] * w, xh[1] + rh[1] * h + c[1] * w, xh[2] + rh[2] * h + c[2] * w]
        return [xh[0] + rh[0] * h, xh[1] + rh[1] * h, xh[2] + rh[2] * h]

    @property
    def value(self) -> np.ndarray:
        return np.array(self.value_list())


def _build(cfg: Section, channel: str, rate_hz: float) -> ScheduledLead:
    sc = cfg.scheduled
    sch = getattr(sc, channel)
    return ScheduledLead(1.0 / rate_hz, min_cutoff_hz=sc.min_cutoff_hz, max_cutoff_hz=sc.max_cutoff_hz,
                         rate_cutoff_hz=sc.rate_cutoff_hz, schedule_cutoff_hz=sc.schedule_cutoff_hz,
                         threshold=sch.threshold, span=sch.span, lead_s=sch.lead_s, interpolate=sch.interpolate)


register("filter", "scheduled", ScheduledParams, _build,
         "core/filters/scheduled.py: low-pass scheduled on the force magnitude, with lead")
