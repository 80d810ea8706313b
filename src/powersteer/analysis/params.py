"""Parameter sections of the analysis room: transparency metrics (``analysis``), the bench and tuning
(``evaluation``) and fault injection with the fault matrix (``faults``).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, model_validator

from powersteer.core.schema import F, Section, Vec3, Vec6

__all__ = [
    "AnalysisParams",
    "EvaluationParams",
    "FaultsParams",
]


class AnalysisParams(Section):
    release_force_n: float = F(
        1.0,
        "release = |F_hand| drops below this (literature.md §3.4); just above the deadband eta_xy = 0.95 N "
        "(SPEC §3.6) and above the filtered static noise max 0.58 N (SPEC §3.4)",
        gt=0.0,
    )
    grasp_force_n: float = F(
        2.0, "hysteresis: the hand counts as on the tool again once |F_hand| rises above this (assumed)", gt=0.0
    )
    stop_speed_mps: float = F(0.001, "stop time: until |v| < 1 mm/s (literature.md §3.4)", gt=0.0)
    contact_force_n: float = F(
        1.0, "probe in contact when |F_probe| >= this; equals the fixture engage threshold (fixture.engage_force_n)",
        gt=0.0,
    )
    lift_off_force_n: float = F(
        0.2, "a lift-off (bounce) is |F_probe| falling below this after contact; hysteresis below "
        "contact_force_n, above probe-sensor noise 0.05 N sigma (filter.probe_force)", gt=0.0,
    )
    min_window_s: float = F(
        0.5, "windows (static, hold, hands-off) found in the data shorter than this are ignored (assumed)", gt=0.0
    )
    window_settle_s: float = F(
        0.2, "skip this long at the start of a found window so transients do not count as noise (assumed)",
        ge=0.0,
    )
    max_lag_s: float = F(
        0.5, "cross-correlation lag search range ±; covers the Butterworth's ~0.1-0.16 s (literature.md §3.3)",
        gt=0.0,
    )
    lag_min_force_std_n: float = F(
        0.5, "phase lag is measured only if the true hand force moves more than this (std, N) (assumed)", gt=0.0
    )
    sparc_cutoff_hz: float = F(10.0, "SPARC fc = 10 Hz (Balasubramanian 2015, literature.md §3.2)", gt=0.0)
    sparc_amp_threshold: float = F(0.05, "SPARC amplitude threshold 0.05 (literature.md §3.2)", gt=0.0, lt=1.0)
    sparc_pad_level: int = F(4, "SPARC zero-padding to 2^(ceil(log2 N) + 4) (literature.md §3.2)", ge=0, le=8)
    passivity_segment_s: float = F(
        2.0, "Welch segment length for the admittance estimate Y = V/F: 0.5 Hz resolution (assumed)", gt=0.0
    )
    passivity_min_coherence: float = F(
        0.5, "Re Y < 0 counts only where the F-v coherence is at least this (assumed)", ge=0.0, le=1.0
    )
    passivity_max_freq_hz: float = F(
        20.0, "passivity is checked up to this frequency, above hand-motion bandwidth (assumed)", gt=0.0
    )

    @model_validator(mode="after")
    def _check(self) -> AnalysisParams:
        if self.release_force_n >= self.grasp_force_n:
            raise ValueError(
                f"release_force_n ({self.release_force_n}) must be below grasp_force_n ({self.grasp_force_n})"
            )
        if self.lift_off_force_n >= self.contact_force_n:
            raise ValueError(
                f"lift_off_force_n ({self.lift_off_force_n}) must be below contact_force_n ({self.contact_force_n})"
            )
        return self


class EvaluationParams(Section):
    """The comparison bench (``powersteer bench``) and tuning (``powersteer tune``): runs, targets, score."""

    seeds: int = F(3, "full bench: sensor-noise seeds per configuration and scenario (assumed)", ge=1, le=100)
    quick_seeds: int = F(1, "--quick: one seed (the CI smoke run; assumed)", ge=1, le=100)
    bias_samples: int = F(
        100, "rebias samples in bench runs (SPEC §3.1 uses 500; 100 cuts the start-up to 1 s of sim time and "
        "only raises the offset error to ~0.03 N at the seed's noise; assumed)", ge=1, le=1_000_000,
    )
    workers: int = F(2, "parallel processes of the bench (the shared machine has 2 cores)", ge=1, le=64)
    quick_static_s: float = F(5.0, "--quick: the static run lasts this long instead of 10 s (assumed)", gt=0.0)
    release_force_n: float = F(
        5.0, "issue 6 target: coasting after a 5 N release; the bench's release run cruises at the speed the "
        "law gives for this hand force (twin.scenario.release_speed_mps is set from it)", gt=0.0,
    )
    stiffness_grid_n_per_m: tuple[Annotated[float, Field(gt=0)], ...] = F(
        (1000.0, 2000.0, 3000.0, 4500.0, 6000.0, 9000.0, 13500.0, 20000.0),
        "hand stiffnesses of the stability sweep (stiff-grip runs); a few hundred to a few thousand N/m "
        "and beyond (literature.md §3.5)",
    )
    stable_settle_s: float = F(
        1.0, "stability criterion: the last this-many seconds of the stiff-grip run (the hand holds at the "
        "stroke's end, twin.scenario.stroke_hold_s = 1.5 s) are examined (assumed)", gt=0.0,
    )
    stable_ptp_n: float = F(
        2.0, "stability criterion: the loop is stable if the true hand force varies by less than this "
        "peak-to-peak in that window (a limit cycle or a growing oscillation exceeds it; as the closed-loop "
        "stiff-grip test) and no safety fault occurred", gt=0.0,
    )
    target_noise_reduction: float = F(
        3.0, "issue 6 target: static max |noise| raw / filtered >= 3 on every axis (seed ~2x, SPEC §3.4)", gt=0.0
    )
    target_phase_lag_ms: float = F(10.0, "issue 6 target: |lag| of the filtered behind the true hand force in "
                                   "circles <= 10 ms (the seed's ~10 ms, SPEC §3.4)", gt=0.0)
    target_coast_mm: float = F(2.0, "issue 6 target: coasting <= 2 mm after a 5 N release", gt=0.0)
    target_lift_offs: int = F(0, "issue 6 target: no lift-offs in palpation", ge=0)
    target_stiffness_n_per_m: float = F(3000.0, "issue 6 target: stable at 3000 N/m hand stiffness", gt=0.0)
    weight_noise: float = F(1.0, "score weight of log2(noise reduction / target) (assumed: equal weights)", ge=0.0)
    weight_lag: float = F(1.0, "score weight of 1 - |lag| / target (assumed)", ge=0.0)
    weight_coast: float = F(1.0, "score weight of 1 - coast / target (assumed)", ge=0.0)
    weight_lift_offs: float = F(1.0, "score weight of -(lift-offs - target) (assumed)", ge=0.0)
    weight_stability: float = F(1.0, "score weight of log2(largest stable stiffness / target) (assumed)", ge=0.0)
    term_clip: float = F(
        2.0, "each score term is clipped to [-clip, 1] so one very bad or very good number cannot dominate "
        "(assumed)", gt=0.0,
    )
    response_f_min_hz: float = F(0.1, "filter frequency response: lowest frequency (assumed)", gt=0.0)
    response_f_max_hz: float = F(20.0, "filter frequency response: highest frequency, below the 50 Hz Nyquist "
                                 "of the 100 Hz wrist sensor (assumed)", gt=0.0)
    response_points: int = F(30, "filter frequency response: log-spaced frequencies (assumed)", ge=3, le=1000)
    speed_points_mps: tuple[Annotated[float, Field(gt=0)], ...] = F(
        (0.02, 0.05, 0.1), "force needed for these speeds, per law (literature.md §3.1 table)"
    )
    figure_wrist_latency_s: float = F(
        0.010, "powersteer figures: the wrist sensor's latency on the twin for the seed's figures: the Robotiq "
        "stream frame is 8.3 ms on the wire (16 bytes at 19200 baud, protocols.md §2.2) plus the URCap relay, "
        "~10 ms, as the closed-loop tests' wire latency (the twin's default twin.wrist.latency_s is 10 ms too)", ge=0.0,
    )
    search_budget: int = F(24, "powersteer tune search: candidate configurations evaluated (assumed; small)",
                           ge=1, le=10_000)
    search_seed: int = F(0, "powersteer tune search: random draws of the candidates", ge=0)
    tune_burn_in_samples: int = F(
        200, "powersteer tune kalman: innovations dropped at the start of each contiguous stretch (the filter's "
        "start-up transient): the steady-state filter's slowest pole, 0.93 at sigma 0.3 N, q 1e4, 100 Hz, decays "
        "to 1e-3 in ~90 samples (assumed)", ge=0, le=100_000,
    )
    tune_min_innovations: int = F(
        100, "powersteer tune kalman: fewest innovations in each half of the data (the fit uses both, the held-out "
        "NIS fits one half and tests the other); more than the whiteness test's lags (assumed)", ge=10,
        le=1_000_000,
    )
    tune_whiteness_lags: int = F(
        50, "powersteer tune kalman: autocorrelation lags of the innovations' whiteness test (Mehra 1970, "
        "literature.md §5.2): 0.5 s at 100 Hz (assumed)", ge=1, le=10_000,
    )
    tune_max_jitter: float = F(
        0.25, "powersteer tune kalman, topics without sequence numbers: a step between samples further than this "
        "fraction of a period from a whole number of periods is irregular; 95 % of the steps must be regular "
        "(assumed; a step is read as that whole number of periods, so up to 0.5 is unambiguous)", gt=0.0, lt=0.5,
    )

    @model_validator(mode="after")
    def _check(self) -> EvaluationParams:
        if self.tune_min_innovations <= self.tune_whiteness_lags + 1:
            raise ValueError(f"tune_min_innovations ({self.tune_min_innovations}) must exceed tune_whiteness_lags "
                             f"+ 1 ({self.tune_whiteness_lags + 1}): the whiteness test needs more samples than lags")
        if self.response_f_min_hz >= self.response_f_max_hz:
            raise ValueError(f"response_f_min_hz ({self.response_f_min_hz}) must be below response_f_max_hz "
                             f"({self.response_f_max_hz})")
        if list(self.stiffness_grid_n_per_m) != sorted(self.stiffness_grid_n_per_m):
            raise ValueError("stiffness_grid_n_per_m must be in increasing order")
        return self



class FaultsParams(Section):
    """Fault injection (:mod:`powersteer.faults`) and the fault matrix (``powersteer faults``, issue 8)."""

    wrist_bias_jump: Vec6 = F((5.0, 0.0, 0.0, 0.0, 0.0, 0.0), "bias_jump fault: a sudden 5 N offset of the wrist "
                              "reading along x (a knock or a thermal step; assumed)")
    probe_bias_jump_n: Vec3 = F((0.0, 0.0, 5.0), "bias_jump fault: a sudden 5 N offset of the probe reading (assumed)")
    delay_s: float = F(0.05, "delay fault: packets held back 50 ms, twice the wrist's stale threshold (assumed)",
                       gt=0.0, le=5.0)
    disagree_gain: float = F(0.2, "disagree fault: the probe sensor passes a fifth of the contact force (a cracked "
                             "housing; assumed)", ge=0.0, le=1.0)
    matrix_bias_samples: int = F(100, "fault matrix: rebias average length (shorter than bias.samples; the rebias "
                                 "is not under test)", ge=10)
    matrix_onset_circles_s: float = F(2.0, "fault matrix: onset 2 s into 'circles' (moving at ~0.13 m/s)", gt=0.0)
    matrix_onset_palpation_s: float = F(4.15, "fault matrix: onset 4.15 s into 'palpation': in contact (~6 N, "
                                        "first touch at ~4.1 s) and still pressing in at ~20 mm/s", gt=0.0)
    matrix_observe_s: float = F(1.5, "fault matrix: the run goes on this long after the onset", gt=0.0)
    matrix_seed: int = F(0, "fault matrix: the twin's noise seed", ge=0)
    matrix_force_margin: float = F(0.10, "acceptance: the contact force stays below (1 + margin) x "
                                   "safety.probe_force_limit_n (issue 8)", ge=0.0)
    matrix_max_detect_dropout_s: float = F(0.030, "acceptance: a dropout is detected within 30 ms (issue 8)",
                                           gt=0.0)
