"""Honeywell Model 31 load cell read through an Arduino's 10-bit ADC (SPEC §2), and its health check.

:class:`LoadCellReader` reads the Arduino's lines of ADC counts and converts them to force with the
calibration ``F = gain_n_per_count * (counts - offset_counts)`` (``devices.loadcell_gain_n_per_count``,
``devices.loadcell_offset_counts``). The cell measures one axis, so each
:class:`~powersteer.core.types.ProbeSample` is ``force_sensor = (0, 0, F)``: the force along the load cell's
own axis, which is the z axis of its frame. The controller rotates it into the base frame with the
``frames.loadcell_zyx_rad`` mount like any probe sensor; the x and y zeros mean "not measured", not "no
force". With the default (negative) gain, compression (the probe pushed into the patient) reads negative z.

The seed found its cell saturated: compression moved the output by one ADC bit and tension by -0.5 V
(SPEC §2). :class:`LoadCellHealth` detects that: an output pinned at 0 or full scale
(:meth:`LoadCellHealth.check_pinned`; the reader also runs this continuously), or an output that does not
follow a known load change (:meth:`LoadCellHealth.check_response`). Its verdicts say why the sensor is
unusable.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from powersteer.core.types import ProbeSample
from powersteer.devices.params import DevicesParams
from powersteer.devices.reader import SerialReader
from powersteer.protocols import loadcell as lc

__all__ = ["LoadCellReader", "LoadCellHealth", "LoadCellVerdict"]


@dataclass(frozen=True, slots=True)
class LoadCellVerdict:
    """Whether the cell can be used, and why (``reason`` is a complete sentence for the operator)."""

    usable: bool
    reason: str
    observed_delta_counts: float | None = None
    expected_delta_counts: float | None = None


class LoadCellHealth:
    """Saturation / stuck-output checks on ADC counts (see the module docstring).

    ``samples`` arguments are sequences of ADC counts (ints) or of the reader's :class:`ProbeSample`, whose
    counts are recovered from the calibration.
    """

    def __init__(
        self,
        gain_n_per_count: float,
        offset_counts: float,
        max_count: int = lc.ADC_MAX_COUNT,
        reference_v: float = 5.0,
        stuck_max_counts: int = 1,
        response_tolerance: float = 0.3,
        min_check_counts: int = 10,
    ) -> None:
        if not math.isfinite(gain_n_per_count) or gain_n_per_count == 0.0:
            raise ValueError(
                f"loadcell: gain_n_per_count must be a finite non-zero N per ADC count, got "
                f"{gain_n_per_count!r}; set devices.loadcell_gain_n_per_count from a calibration"
            )
        if not 0.0 < response_tolerance < 1.0:
            raise ValueError(f"loadcell: response_tolerance must be in (0, 1), got {response_tolerance!r}")
        self.gain = float(gain_n_per_count)
        self.offset = float(offset_counts)
        self.max_count = int(max_count)
        self.reference_v = float(reference_v)
        self.stuck_max_counts = int(stuck_max_counts)
        self.tolerance = float(response_tolerance)
        self.min_check_counts = int(min_check_counts)

    @classmethod
    def from_config(cls, devices: DevicesParams) -> LoadCellHealth:
        d = devices
        return cls(d.loadcell_gain_n_per_count, d.loadcell_offset_counts, d.loadcell_adc_max_count,
                   d.loadcell_adc_reference_v, d.loadcell_stuck_max_counts, d.loadcell_response_tolerance,
                   d.loadcell_min_check_counts)

    def counts(self, samples: Sequence) -> np.ndarray:
        """ADC counts of ``samples`` (ints, or ProbeSamples converted back through the calibration)."""
        out = []
        for s in samples:
            if isinstance(s, ProbeSample):
                f = float(s.force_sensor[2])
                out.append(math.nan if math.isnan(f) else round(f / self.gain + self.offset))
            else:
                out.append(float(s))
        a = np.asarray(out, dtype=float)
        return a[np.isfinite(a)]

    def _volts(self, counts: float) -> float:
        return counts * self.reference_v / self.max_count

    def check_pinned(self, samples: Sequence) -> LoadCellVerdict:
        """Unusable when every sample sits at 0 or at full scale (the amplifier is saturated)."""
        c = self.counts(samples)
        if c.size == 0:
            raise ValueError("loadcell: check_pinned needs at least one finite sample")
        for level, name in ((0, "0 (ADC bottom)"), (self.max_count, f"{self.max_count} (ADC full scale)")):
            if np.all(c == level):
                return LoadCellVerdict(
                    False,
                    f"loadcell unusable: output pinned at {name} for all {c.size} samples; the cell or its "
                    "amplifier is saturated (check the amplifier gain and the reference voltage)",
                )
        return LoadCellVerdict(True, f"loadcell output not pinned ({c.min():.0f}..{c.max():.0f} counts)")

    def check_response(
        self, samples_before: Sequence, samples_after: Sequence, expected_delta_n: float
    ) -> LoadCellVerdict:
        """Compare the output before and after a known load change of ``expected_delta_n``.

        ``expected_delta_n`` is the change of the force along the cell's axis (z of its frame; with the
        default calibration compression is negative). The median count of each set is compared with the change
        the calibration predicts, ``expected_delta_n / gain`` counts. Unusable when either set is pinned, when
        the output moved by at most ``stuck_max_counts`` (stuck: the seed's compression case), or when it
        moved by a fraction of the prediction outside ``1 ± response_tolerance`` (saturated on one side, wrong
        sign or a wrong calibration). ValueError when the change is too small to judge.
        """
        if not math.isfinite(expected_delta_n):
            raise ValueError(f"loadcell: expected_delta_n must be finite, got {expected_delta_n!r}")
        expected = expected_delta_n / self.gain
        if abs(expected) < self.min_check_counts:
            need = self.min_check_counts * abs(self.gain)
            raise ValueError(
                f"loadcell: a {expected_delta_n:+.3g} N change moves a calibrated cell by only "
                f"{expected:+.1f} counts; apply at least {need:.3g} N ({self.min_check_counts} counts) to "
                "judge the response"
            )
        for which, group in (("before", samples_before), ("after", samples_after)):
            if self.counts(group).size == 0:
                raise ValueError(f"loadcell: check_response needs finite samples {which} the load change")
            v = self.check_pinned(group)
            if not v.usable:
                return LoadCellVerdict(False, v.reason + f" ({which} the load change)", None, expected)
        before = float(np.median(self.counts(samples_before)))
        after = float(np.median(self.counts(samples_after)))
        observed = after - before
        dv_obs, dv_exp = self._volts(observed), self._volts(expected)
        if abs(observed) <= self.stuck_max_counts:
            return LoadCellVerdict(
                False,
                f"loadcell unusable: stuck: the output moved by {observed:+.0f} counts "
                f"({dv_obs * 1e3:+.1f} mV) while a {expected_delta_n:+.3g} N load change should move it by "
                f"{expected:+.0f} counts "
                f"({dv_exp:+.3f} V); the cell or its amplifier is saturated (the seed's cell did the same: "
                "compression moved it by one ADC bit)",
                observed, expected,
            )
        ratio = observed / expected
        tol = self.tolerance
        if abs(ratio - 1.0) > tol:
            return LoadCellVerdict(
                False,
                f"loadcell unusable: the output moved by {observed:+.0f} counts ({dv_obs:+.3f} V), "
                f"{ratio * 100:.0f} % of the {expected:+.0f} counts a {expected_delta_n:+.3g} N change "
                f"should give (allowed {100 * (1 - tol):.0f}-{100 * (1 + tol):.0f} %); saturated on one "
                "side, reversed, or devices.loadcell_gain_n_per_count is wrong",
                observed, expected,
            )
        return LoadCellVerdict(
            True,
            f"loadcell responds as calibrated: {observed:+.0f} counts for the expected {expected:+.0f} "
            f"({ratio * 100:.0f} %)",
            observed, expected,
        )


class LoadCellReader(SerialReader[ProbeSample]):
    """The Arduino load cell: counts -> ``ProbeSample(force_sensor=(0, 0, F))`` (see the module docstring).

    The first line after opening is dropped (it may be the tail of a line cut by the open). A ``nan`` line is
    delivered as NaN. While running, ``devices.loadcell_pinned_samples`` samples in a row at 0 or full scale
    set :attr:`verdict` unusable and report it in ``last_error``; :meth:`check_response` runs the load-change
    check and stores its verdict too.
    """

    kind = "loadcell"

    def __init__(
        self,
        device: str,
        baud: int = 9600,
        gain_n_per_count: float | None = None,
        offset_counts: float | None = None,
        *,
        devices: DevicesParams | None = None,
    ) -> None:
        super().__init__(device, baud, devices)
        d = self.cfg
        self.gain_n_per_count = (
            d.loadcell_gain_n_per_count if gain_n_per_count is None else float(gain_n_per_count)
        )
        self.offset_counts = d.loadcell_offset_counts if offset_counts is None else float(offset_counts)
        self.health = LoadCellHealth(
            self.gain_n_per_count, self.offset_counts, d.loadcell_adc_max_count, d.loadcell_adc_reference_v,
            d.loadcell_stuck_max_counts, d.loadcell_response_tolerance, d.loadcell_min_check_counts,
        )
        self.verdict: LoadCellVerdict | None = None
        self.latest_counts: int | float | None = None
        self._pinned_level: float | None = None
        self._pinned_run = 0

    @property
    def hint(self) -> str:  # type: ignore[override]
        return f"is the Arduino plugged in and running the load-cell sketch at {self.baud} baud?"

    def _make_decoder(self) -> lc.LoadcellDecoder:
        return lc.LoadcellDecoder(
            max_count=self.cfg.loadcell_adc_max_count, skip_first_line=True, allow_nan=True
        )

    def force_n(self, counts: float) -> float:
        """The calibration: force along the cell's axis (N) for an ADC count."""
        return self.gain_n_per_count * (counts - self.offset_counts)

    def _sample(self, t: float, seq: int, frame: lc.LoadcellFrame) -> ProbeSample:
        c = frame.count
        self.latest_counts = c
        self._watch_pinned(c)
        return ProbeSample(t=t, seq=seq, force_sensor=np.array((0.0, 0.0, self.force_n(c)), dtype=float))

    def _watch_pinned(self, c: float) -> None:
        top = self.cfg.loadcell_adc_max_count
        if c == 0 or c == top:
            if self._pinned_level == c:
                self._pinned_run += 1
            else:
                self._pinned_level, self._pinned_run = c, 1
            if self._pinned_run == self.cfg.loadcell_pinned_samples:
                v = self.health.check_pinned([c] * self._pinned_run)
                self.verdict = v
                self._report(f"{v.reason} on {self.device}; the probe force is unusable")
        else:
            self._pinned_level, self._pinned_run = None, 0

    def _is_nan(self, sample: ProbeSample) -> bool:
        return math.isnan(float(sample.force_sensor[2]))

    def check_response(
        self, samples_before: Sequence, samples_after: Sequence, expected_delta_n: float
    ) -> LoadCellVerdict:
        """:meth:`LoadCellHealth.check_response`; the verdict is also stored in :attr:`verdict` (and reported
        in ``last_error`` when unusable)."""
        v = self.health.check_response(samples_before, samples_after, expected_delta_n)
        self.verdict = v
        if not v.usable:
            self._report(f"{v.reason} on {self.device}")
        return v
