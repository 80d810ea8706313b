"""Parameter sections of the probe-force correction (SPEC §4, issue 7; TOML key ``probe_correction``).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from powersteer.core.params import ProbeOnlineParams
from powersteer.core.schema import F, NonNegVec3, Section

__all__ = [
    "ProbeNetworkParams",
    "ProbeLinearParams",
    "ProbeCollectParams",
    "ProbeCorrectionParams",
]


# --------------------------------------------------------------------------------------------
# Probe-force correction (SPEC §4; issue 7)
# --------------------------------------------------------------------------------------------
class ProbeNetworkParams(Section):
    hidden: int = F(20, "SPEC §4: one hidden layer of 20 sigmoid neurons per axis", ge=1, le=200)
    train_fraction: float = F(0.70, "SPEC §4: random 70/15/15 split (4620/990/990 of 6600)", gt=0.0, lt=1.0)
    validation_fraction: float = F(0.15, "SPEC §4: random 70/15/15 split", gt=0.0, lt=1.0)
    max_epochs: int = F(
        200, "Levenberg-Marquardt epochs at most per axis (MATLAB trainlm: 1000; early stopping usually ends "
        "it far sooner; assumed)", ge=1,
    )
    max_fail: int = F(
        6, "early stopping: this many epochs in a row without a better validation error (MATLAB trainlm "
        "max_fail = 6)", ge=1,
    )
    mu_initial: float = F(1e-3, "Marquardt damping at the start (MATLAB trainlm mu = 0.001)", gt=0.0)
    mu_decrease: float = F(0.1, "damping factor after a successful step (MATLAB trainlm mu_dec = 0.1)", gt=0.0, lt=1.0)
    mu_increase: float = F(10.0, "damping factor after a failed step (MATLAB trainlm mu_inc = 10)", gt=1.0)
    mu_max: float = F(1e10, "training stops when the damping exceeds this (MATLAB trainlm mu_max = 1e10)", gt=0.0)
    seed: int = F(0, "random split and initial weights", ge=0)

    @model_validator(mode="after")
    def _check(self) -> ProbeNetworkParams:
        if self.train_fraction + self.validation_fraction >= 1.0:
            raise ValueError(
                f"train_fraction + validation_fraction ({self.train_fraction} + {self.validation_fraction}) must "
                "be below 1 so that some samples are left for the test split"
            )
        return self


class ProbeLinearParams(Section):
    lags: int = F(
        8, "past readings per axis in the linear inverse (an FIR inverse of the housing's creep; 8 x 20 ms "
        "covers half the 0.3 s creep time constant; chosen on the twin)", ge=0, le=50,
    )
    play_widths_n: tuple[Annotated[float, Field(gt=0)], ...] = F(
        (0.3, 0.8), "widths of the play (backlash) operators on each reading axis: a Prandtl-Ishlinskii "
        "hysteresis inverse (Brokate & Sprekels; chosen on the twin, of the order of the housing's play)",
    )
    cubic: bool = F(True, "odd cubic terms per axis for the housing's soft saturation")
    ridge: float = F(1e-6, "Tikhonov regularisation of the least-squares fit, relative to the mean feature power",
                     ge=0.0)
    forgetting: float = F(
        0.999, "recursive least squares forgetting factor: memory ~ 1 / (1 - lambda) = 1000 samples = 20 s at "
        "50 Hz (chosen on the twin's drift test among 0.999, 0.9995, 0.9998)", gt=0.9, le=1.0,
    )
    initial_covariance: float = F(
        20.0, "recursive least squares: P0 = this x (the batch fit's normalised inverse Gram) / N_eff, a prior worth "
        "N_eff / this = 100 samples (2 s) of the previous fit; larger forgets the previous day's fit faster (chosen "
        "on the twin's drift test)", gt=0.0,
    )
    noise_penalty: float = F(
        4.0, "the fit (and its online re-fit) weighs the correction's response to the sensor's own noise this many "
        "times more than the sensor noise already in the data: kappa x E[(dphi . theta)^2] is added to the squared "
        "error (dphi: the features' change under sensor noise). Unpenalised, the strongly collinear features "
        "(reading vs its play operators) cancel with large weights and pass ~5.5x the sensor noise (0.28 N per "
        "axis on the twin); kappa = 4 gives 0.24 / 0.20 / 0.15 N for same-day RMSE x 1.08, and, carried into the "
        "recursive re-fit, keeps the re-fitted map as quiet as the fit its hold band was sized on (unpenalised "
        "re-fit: 0.68 N). Chosen on the default twin (issue 7); 0 = plain least squares", ge=0.0,
    )
    output_hold_sigmas: float = F(
        4.0, "hold band of the corrected force, in units of the fitted map's output noise per axis "
        "(core.probe_correction.LinearHysteresisCorrection): the output is held while the map's value stays "
        "within the band, so changes within the map's own noise are not passed on and a held force reads steady. "
        "The noise is coloured (5-10 Hz) and the probe filter passes it (filtered hold sigma = the per-sample sigma "
        "on the twin); at 3 sigma a noise peak leaving the band was taken as the new value and walked the held "
        "force on one of four seeds (issue 7); 0 = off", ge=0.0,
    )
    output_follow: float = F(
        0.02, "inside the hold band the output creeps toward the map's value by this fraction per probe reading "
        "(a first-order smoother of 50 readings = 1 s at 50 Hz: it passes about 0.1 x the map's white noise, less "
        "of its 5-10 Hz band): a held bias decays and an online re-fit's improvement comes through (with 0 the "
        "output stayed on the day-0 value while the re-fit's error fell below the band); 0 = hold still",
        ge=0.0, le=1.0,
    )
    output_snap: float = F(
        1.0, "leaving the band, the output jumps to the map's value if the change exceeds this many half-widths, "
        "else it is dragged along by the band's edge (a play operator); 1 = always jump: a touch-down is not "
        "trailed by the band (a play's lag tipped the twin's touch-down into the sensor-jump fault, issue 7)",
        ge=1.0,
    )
    penalty_interval: int = F(
        50, "online re-fit: the noise penalty enters the recursive least squares as one block of pseudo-observations "
        "every this many re-fit steps (50 = 1 s at the probe's 50 Hz; weighted by the steps it stands for)", ge=1,
    )
    reference_hands_off_n: float = F(
        1.0, "the wrist sensor is a valid reference only while the hand is off the tool: |F_hand| below this "
        "(analysis.release_force_n)", gt=0.0,
    )


class ProbeCollectParams(Section):
    samples: int = F(6600, "SPEC §4: the seed recorded 6600 samples", ge=50, le=10_000_000)
    min_force_n: float = F(2.0, "weakest press peak, N (assumed)", ge=0.0)
    max_force_n: float = F(
        20.0, "strongest press peak, N: covers palpation's ~10 N (twin.scenario.palpation_force_n) with its "
        "overshoot at touch-down and the probe-force limit safety.probe_force_limit_n = 20 N", gt=0.0, le=60.0,
    )
    axial_fraction: float = F(
        0.5, "share of presses along the probe axis +- 30 deg (the way a probe is pressed on a patient; the rest "
        "are in any direction; assumed)", ge=0.0, le=1.0,
    )
    rise_s: tuple[Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)]] = F(
        (1.5, 3.0), "press rise (and fall) time range, s: a slow hand press (assumed)"
    )
    fast_fraction: float = F(
        0.3, "share of quick presses, rising in probe_correction.collect.fast_rise_s: a touch-down loads the probe "
        "within a few probe samples, and a creep inverse fitted on slow presses alone lags it (issue 7: on the "
        "twin the corrected force trailed a touch-down by ~5 N over 40 ms, which the sensor-jump test flags)",
        ge=0.0, le=1.0,
    )
    fast_rise_s: tuple[Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)]] = F(
        (0.04, 0.25), "quick press rise (and fall) time range, s: 2-12 probe samples (assumed; the twin's "
        "touch-down at the default descent takes ~0.05-0.1 s)"
    )
    hold_s: tuple[Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)]] = F(
        (0.3, 1.5), "press hold time range, s (assumed)"
    )
    rest_s: tuple[Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)]] = F(
        (0.3, 1.0), "pause between presses, s (assumed)"
    )
    settle_s: float = F(1.0, "hands off and still before zeroing both sensors (assumed)", ge=0.0)
    seed: int = F(0, "random press sequence", ge=0)

    @model_validator(mode="after")
    def _check(self) -> ProbeCollectParams:
        if self.min_force_n >= self.max_force_n:
            raise ValueError(f"min_force_n ({self.min_force_n}) must be below max_force_n ({self.max_force_n})")
        for name in ("rise_s", "fast_rise_s", "hold_s", "rest_s"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name} = ({lo}, {hi}): the first (shortest) must not exceed the second")
        return self



class ProbeCorrectionParams(Section):
    file: str = F(
        "", "a correction (.npz) written by 'powersteer probe-correction fit', applied to every probe reading in "
        "the sensor frame before contact compensation; empty = the raw reading (SPEC §3.5)",
    )
    method: Literal["network", "linear_hysteresis"] = F(
        "linear_hysteresis", "what 'probe-correction fit' saves: the seed's networks (SPEC §4) or the linear "
        "calibration with a hysteresis inverse, re-fittable online (issue 7: chosen by the drift test)",
    )
    next_day_warmup_fraction: float = F(
        0.3, "drift test: the first 30 % of the next day's stream (~40 s of presses) is the online re-fit's "
        "warm-up; every method's next-day error is measured on the rest (assumed)", ge=0.0, lt=1.0,
    )
    sensor_noise_std_n: NonNegVec3 = F(
        (0.05, 0.05, 0.05), "the probe sensor's own white noise per sensor axis (N), propagated through a fitted "
        "correction to give its output noise (as twin.probe.noise_std_n and filter.probe_force; assumed)",
    )
    match_probe_filter: bool = F(
        True, "with a correction attached, the probe filter's measurement noise is the larger of "
        "filter.probe_force.measurement_std and the correction's output noise (a Kalman filter's R is the noise "
        "of what it is fed; the creep inverse amplifies the sensor noise ~6x)",
    )
    online: ProbeOnlineParams = F(ProbeOnlineParams(), "issue 7: the online re-fit in the live controller")
    network: ProbeNetworkParams = F(ProbeNetworkParams(), "SPEC §4")
    linear: ProbeLinearParams = F(ProbeLinearParams(), "issue 7")
    collect: ProbeCollectParams = F(ProbeCollectParams(), "SPEC §4: the paired data")
