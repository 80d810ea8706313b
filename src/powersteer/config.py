"""The one validated configuration schema of powersteer.

Every parameter of the system lives here, with its default and the source of that default
(the field's ``source``). "SPEC §x" refers to the project's restatement of the source report;
"seed §x" to the report itself. Values are SI: N, N·m, m, m/s, rad, rad/s, s, Hz.

Configuration is loaded from TOML (``load_config``), optionally overridden by dotted
``key=value`` strings (``--set`` on the command line), and printed back as commented TOML
(``dump_toml``). A wrong value raises :class:`ConfigError` naming the key, the value and what
is allowed.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

__all__ = [
    "Config",
    "ConfigError",
    "load_config",
    "config_from_dict",
    "apply_overrides",
    "dump_toml",
    "field_source",
]


class ConfigError(ValueError):
    """A configuration value is wrong; the message names the key, the value and the fix."""


def F(default: Any, source: str, **kw: Any) -> Any:
    """A field with a default and the documented source of that default."""
    return Field(default, json_schema_extra={"source": source}, **kw)


Vec3 = tuple[float, float, float]
PosVec3 = tuple[
    Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)]
]
NonNegVec3 = tuple[
    Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)]
]


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


# --------------------------------------------------------------------------------------------
# Rates and timing
# --------------------------------------------------------------------------------------------
class ControlConfig(Section):
    rate_hz: float = F(
        500.0,
        "UR e-Series RTDE rate 500 Hz (CB3: 125 Hz), protocols.md §1.6; the filter predicts every cycle "
        "(SPEC §3.4 upsampling)",
        ge=10.0,
        le=1000.0,
    )

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


class SensorRates(Section):
    wrist_rate_hz: float = F(100.0, "SPEC §3.4: the seed's filter ran at the wrist-sensor rate, 100 Hz",
                             gt=0.0, le=10000.0)
    probe_rate_hz: float = F(50.0, "SPEC §2: Variense FSE103 reported at 50 Hz", gt=0.0, le=10000.0)


# --------------------------------------------------------------------------------------------
# Bias
# --------------------------------------------------------------------------------------------
class BiasConfig(Section):
    samples: int = F(500, "SPEC §3.1: the seed averaged N = 500 samples at the home pose", ge=1, le=1_000_000)
    max_force_std_n: float = F(
        0.6,
        "stillness test: about 2x the seed's static force noise sigma (~0.3 N, literature.md §5.1)",
        gt=0.0,
    )
    max_torque_std_nm: float = F(
        0.06, "stillness test: about 2x the assumed static torque noise sigma (0.03 N·m)", gt=0.0
    )


# --------------------------------------------------------------------------------------------
# Frames
# --------------------------------------------------------------------------------------------
class FramesConfig(Section):
    wrist_zyx_rad: Vec3 = F(
        (-math.pi / 2, 0.0, 0.0),
        "SPEC §3.2: Robotiq base_R_sensor at home as ZYX Euler (-pi/2, 0, 0)",
    )
    probe_zyx_rad: Vec3 = F(
        (math.pi / 2, -math.pi / 2, 0.0),
        "SPEC §3.2: Variense base_R_sensor at home as ZYX Euler (pi/2, -pi/2, 0)",
    )
    loadcell_zyx_rad: Vec3 = F(
        (0.0, math.pi, 0.0),
        "SPEC §3.2: Honeywell 1-axis load cell base_R_sensor at home as ZYX Euler (0, pi, 0)",
    )
    wrist_origin_tcp_m: Vec3 = F(
        (0.0, 0.0, -0.2),
        "wrist-sensor measuring origin in the TCP (probe-tip) frame: a 0.2 m housing + probe below the "
        "sensor (the twin's default tool, twin.tool)",
    )
    grip_point_tcp_m: Vec3 = F(
        (0.03, 0.0, -0.15),
        "where the hand holds the housing, TCP frame; hand torques are taken about this point and the "
        "commanded rotation is about it, so a pure push moves the handle without turning it (twin.tool)",
    )
    mode: Literal["kinematic", "fixed"] = F(
        "kinematic",
        "SPEC §3.2 gives the rotations at the home pose; 'kinematic' carries them with the tool "
        "(base_R_sensor = base_R_tcp @ tcp_R_sensor), 'fixed' uses them at every pose as the seed did",
    )


# --------------------------------------------------------------------------------------------
# Gravity
# --------------------------------------------------------------------------------------------
class GravityConfig(Section):
    model: Literal["seed", "ten_param", "none"] = F(
        "ten_param",
        "SPEC §3.3: the general 10-parameter model covers the seed's zeroed-at-home case and more",
    )
    g_mps2: float = F(9.81, "SPEC §3.3: g = 9.81 m/s²", gt=0.0, le=20.0)
    mass_kg: float = F(0.48, "SPEC §3.3: tool (housing + probe) weighed 0.48 kg on a scale", ge=0.0, le=10.0)
    com_m: Vec3 = F(
        (-0.0125, -0.00033, 0.0),
        "SPEC §3.3: identified c_x, c_y = (-0.01250, -0.00033) m; c_z not identified by the seed",
    )
    force_bias_n: Vec3 = F((0.0, 0.0, 0.0), "zero until identified (SPEC §3.3 ten-parameter model)")
    torque_bias_nm: Vec3 = F((0.0, 0.0, 0.0), "zero until identified (SPEC §3.3 ten-parameter model)")
    zeroed_at_home: bool = F(
        True,
        "SPEC §3.1/§3.3: the sensor is rebiased at the home pose, so compensation adds back w_grav(home)",
    )
    calibration_file: str = F(
        "",
        "path to a calibration TOML written by 'powersteer calibrate gravity'; empty = use the values here",
    )
    min_poses: int = F(
        3,
        "SPEC §3.3: the ten-parameter model needs >= 3 gravity directions (literature.md §6.2); "
        "the same floor is applied to the seed model",
        ge=3,
        le=10_000,
    )
    max_condition_number: float = F(
        100.0,
        "identification refuses a pose set whose unit-gravity design matrix is worse conditioned than this "
        "(1 = directions spread evenly over the sphere; literature.md §6.2 'check cond(H)'); 100 still "
        "accepts poses tilted +-15 deg about two axes from one direction (cond ~ 12-15) and refuses "
        "+-15 deg about one axis only (cond ~ 170) (assumed)",
        ge=1.0,
    )


# --------------------------------------------------------------------------------------------
# Calibration (powersteer calibrate bias | gravity)
# --------------------------------------------------------------------------------------------
class CalibrationConfig(Section):
    poses: int = F(32, "SPEC §3.3: the seed drove K = 32 static poses", ge=3, le=1000)
    samples_per_pose: int = F(1000, "SPEC §3.3: 1000 samples averaged per pose", ge=1, le=1_000_000)
    settle_s: float = F(
        2.0, "literature.md §6.2: KTH force_torque_tools waits 2 s after each move before measuring", ge=0.0, le=60.0
    )
    holdout: int = F(
        4, "poses left out of the fit to validate it (literature.md §6.2 'plus held-out poses'; assumed 4 of 32)",
        ge=0, le=100,
    )
    max_tilt_deg: float = F(
        60.0,
        "largest tilt of the probe away from straight down; wide tilts condition the fit (literature.md §6.2: "
        "directions well spread over the sphere) and 60 deg stays clear of the UR5's wrist limits (assumed)",
        gt=0.0, le=90.0,
    )
    spin_deg: float = F(
        30.0, "the tool also turns about its own axis by up to +-this from pose to pose, so joint 6 (and a "
        "cable's twist) varies too (assumed)", ge=0.0, le=180.0,
    )
    pivot_tcp_m: Vec3 = F(
        (0.0, 0.0, -0.2),
        "tilts turn the tool about this point (TCP frame): the wrist-sensor origin (frames.wrist_origin_tcp_m), "
        "so the flange stays near the home pose",
    )
    speed: float = F(
        0.1, "moveL speed, m/s (the twin takes it as rad/s for rotations too): slow, below ISO 10218's reduced "
        "speed 0.25 m/s (literature.md §4.3)", gt=0.0, le=0.25,
    )
    accel: float = F(0.5, "moveL acceleration, m/s² (assumed)", gt=0.0, le=5.0)
    still_linear_mps: float = F(0.002, "the robot counts as still when its TCP moves slower than this (assumed)",
                                gt=0.0)
    still_angular_rps: float = F(0.01, "... and turns slower than this (assumed)", gt=0.0)
    still_poll_s: float = F(0.1, "while not still, look again after this long (assumed)", gt=0.0)
    still_timeout_s: float = F(10.0, "give up when the robot is not still this long after the settle time "
                               "(assumed)", gt=0.0)
    max_drift_force_n: float = F(
        0.1, "stillness of a pose's readings: the mean of its second half of samples may differ from the first "
        "half's by at most this (creep, a touch; about 10x the half-mean noise of 1000 samples; assumed)", gt=0.0,
    )
    max_drift_torque_nm: float = F(0.01, "as max_drift_force_n for torques (assumed)", gt=0.0)
    drift_sigmas: float = F(
        4.0, "... plus this many standard errors of that difference (2 std / sqrt(N)), so that few samples "
        "with white noise pass (assumed)", ge=0.0,
    )
    pose_retries: int = F(1, "a pose whose readings fail the stillness checks is measured again this often "
                          "before the calibration stops (assumed)", ge=0, le=10)
    read_timeout_factor: float = F(
        2.0, "reading N samples may take this many times N / sensors.wrist_rate_hz, plus read_timeout_extra_s "
        "(assumed)", ge=1.0
    )
    read_timeout_extra_s: float = F(1.0, "see read_timeout_factor: the time the first sample may take (assumed)",
                                    gt=0.0)
    unexplained_ratio: float = F(
        3.0,
        "a residual RMS above this many times the noise floor (the per-pose standard error of the mean) is "
        "reported as a pose-dependent load the gravity model cannot explain, e.g. cable drag (SPEC §3.3; "
        "assumed)",
        gt=1.0,
    )
    force_resolution_n: float = F(
        0.01, "Robotiq stream resolution 0.01 N (protocols.md §2.2): the noise floor includes its rounding, "
        "resolution/sqrt(12) per pose mean", ge=0.0,
    )
    torque_resolution_nm: float = F(0.001, "Robotiq stream resolution 0.001 N·m (protocols.md §2.2)", ge=0.0)
    identify_mount: bool = F(
        False, "also identify the wrist sensor's mounting rotation from the forces (literature.md §6.1, Bagge "
        "Carlson 2019) and compare it with frames.wrist_zyx_rad (SPEC §3.2 welcomes it)",
    )
    mount_tolerance_deg: float = F(
        1.0, "an identified mount further than this from frames.wrist_zyx_rad is reported (assumed; with "
        "the seed's noise the fit resolves ~0.1-0.4 deg, worst about the tool axis)", gt=0.0,
    )
    out_dir: str = F("calibration", "reports go to a time-stamped folder under this one")


# --------------------------------------------------------------------------------------------
# Filters
# --------------------------------------------------------------------------------------------
class KalmanChannel(Section):
    measurement_std: PosVec3 = F(
        (0.3, 0.3, 0.08),
        "literature.md §5.1: seed max |noise| 1.15/1.06/0.31 N over 10 s is ~3.5-4 sigma",
    )
    jerk_psd: PosVec3 = F(
        (1.0e4, 1.0e4, 1.0e4),
        "literature.md §3.3/§5.3: white-jerk spectral density q = 1e4 gives ~half the noise at ~2 Hz peak",
    )
    derivative_r_scale: float = F(
        1.0,
        "seed 9-state filter: R of the finite-difference derivatives = scale x their exact variance "
        "(2 sigma²/dt², 6 sigma²/dt⁴); the seed tuned R by hand (SPEC §3.4)",
        gt=0.0,
    )


class ButterworthConfig(Section):
    order: int = F(5, "SPEC §3.4: the seed compared a 5th-order Butterworth", ge=1, le=10)
    cutoff_hz: float = F(5.0, "SPEC §3.4: 5 Hz cutoff", gt=0.0)


class OneEuroConfig(Section):
    min_cutoff_hz: float = F(1.0, "literature.md §2: authors' starting point fc_min = 1 Hz", gt=0.0)
    beta: float = F(0.0, "literature.md §2: authors' starting point beta = 0 (Hz per N/s)", ge=0.0)
    d_cutoff_hz: float = F(1.0, "literature.md §2: reference default dcutoff = 1 Hz", gt=0.0)


class ScheduledChannel(Section):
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


class ScheduledConfig(Section):
    min_cutoff_hz: float = F(0.5, "cut-off at rest: 0.5 Hz smooths 100 Hz white noise by ~8x in sigma "
                             "(first-order low-pass; tuned on the twin, docs/bench)", gt=0.0)
    max_cutoff_hz: float = F(15.0, "cut-off while the hand pushes: 15 Hz (a 10.6 ms delay, which the lead "
                             "predicts away) keeps the motion smooth; 50 Hz met the lag target with 3.5x the "
                             "velocity jitter (tuned on the twin, docs/bench)", gt=0.0)
    rate_cutoff_hz: float = F(3.0, "smoothing of the rate used for the lead: above the 0.5-2 Hz of hand "
                              "guiding (tuned on the twin, docs/bench)", gt=0.0)
    schedule_cutoff_hz: float = F(5.0, "smoothing of the measurement the schedule reads: a 5 Hz low-pass cuts "
                                  "0.3 N white noise at 100 Hz to ~0.11 N (tuned on the twin, docs/bench)", gt=0.0)
    wrist_force: ScheduledChannel = F(ScheduledChannel(), "hand force: thresholds in N")
    wrist_torque: ScheduledChannel = F(
        ScheduledChannel(threshold=0.11, span=0.18),
        "hand torque: the force channel's N scaled by the 0.18 m grip radius of law.deadband.alpha_ang (N·m)",
    )
    probe_force: ScheduledChannel = F(
        ScheduledChannel(threshold=1.0, span=1.0, lead_s=0.0, interpolate=False),
        "probe force: threshold above the probe's noise (~0.3 N max); no lead, so the estimate subtracted from "
        "each wrist sample (SPEC §3.5) is not pushed further ahead of that older sample; not interpolated (the "
        "contact compensation and the force limit use its newest estimate)",
    )


FilterKind = Literal[
    "seed_kalman", "kalman", "kalman_steady", "butterworth", "one_euro", "butter_kalman", "scheduled", "none"
]


class FilterConfig(Section):
    kind: FilterKind = F(
        "scheduled",
        "the bench's winner on the twin (docs/README.md, docs/bench/bench.md: the only configuration meeting all "
        "five targets); the seed's 9-state Kalman filter (SPEC §3.4) is configs/seed.toml",
    )
    wrist_force: KalmanChannel = F(KalmanChannel(), "SPEC §3.4: hand-force filter")
    wrist_torque: KalmanChannel = F(
        KalmanChannel(measurement_std=(0.03, 0.03, 0.03), jerk_psd=(1.0e2, 1.0e2, 1.0e2)),
        "SPEC §3.4: hand-torque filter; sigma 0.03 N·m is the issue's gravity-test torque noise",
    )
    probe_force: KalmanChannel = F(
        KalmanChannel(measurement_std=(0.05, 0.05, 0.05)),
        "SPEC §3.4: probe-force filter; 0.05 N sigma for a 3-axis probe sensor (assumed)",
    )
    butterworth: ButterworthConfig = F(ButterworthConfig(), "SPEC §3.4")
    one_euro: OneEuroConfig = F(OneEuroConfig(), "literature.md §2")
    scheduled: ScheduledConfig = F(
        ScheduledConfig(), "core/filters/scheduled.py: low-pass scheduled on the force magnitude, with lead"
    )


# --------------------------------------------------------------------------------------------
# Laws
# --------------------------------------------------------------------------------------------
class DeadbandLaw(Section):
    alpha_lin: PosVec3 = F((0.0125, 0.0125, 0.0125), "SPEC §3.6: alpha = 0.0125 (m/s)/N for x, y, z")
    eta_force_n: NonNegVec3 = F((0.95, 0.95, 0.25), "SPEC §3.6: eta = 0.95 N (x, y), 0.25 N (z)")
    alpha_ang: PosVec3 = F(
        (0.4, 0.4, 0.4),
        "not in the seed: matching the tip speed omega·r of a hand force F at an effective grip radius "
        "r = 0.18 m to the linear law gives alpha / r² ≈ 0.4 (rad/s)/(N·m); measured on the twin, palpation "
        "with probe-skin friction 0.2 stays stable up to 0.8 and oscillates at 1.25, so 0.4 keeps a 2x margin",
    )
    eta_torque_nm: NonNegVec3 = F(
        (0.17, 0.17, 0.17),
        "not in the seed: eta_torque = eta_xy · r with r = 0.18 m; above the wrist sensor's torque noise "
        "(max ~0.1 N·m at sigma 0.03 N·m)",
    )


class SigmoidLaw(Section):
    form: Literal["logistic", "tanh"] = F(
        "logistic",
        "SPEC §3.6: the seed's sigmoid undershoots the linear law and is non-linear at the 0 m/s crossing; "
        "a shifted logistic in |F| (literature.md §1 hypothesis, offset so v(0) = 0) does both; 'tanh' is "
        "v = v_max·tanh(F / force_scale_n)",
    )
    v_max_mps: float = F(
        0.15, "Finocchi-style sigmoid; parameters not in the seed (SPEC §3.6): saturation speed", gt=0.0
    )
    force_scale_n: float = F(
        6.0, "tanh form: v = v_max·tanh(F / scale) reaches 0.76 v_max at F = scale (assumed)", gt=0.0
    )
    omega_max_rps: float = F(0.5, "angular counterpart of v_max (assumed)", gt=0.0)
    torque_scale_nm: float = F(0.6, "angular counterpart of force_scale_n at r = 0.1 m (assumed)", gt=0.0)
    force_center_n: float = F(
        8.0,
        "logistic form: half of v_max at |F| ≈ center; 8 N with width 2 N stays under the seed's linear law "
        "for |F| > 1.2 N (assumed; the seed gives no numbers)",
        gt=0.0,
    )
    force_width_n: float = F(2.0, "logistic form: width k⁻¹ of the logistic in force (assumed)", gt=0.0)
    torque_center_nm: float = F(
        0.8, "logistic form: angular counterpart of force_center_n at r = 0.1 m (assumed)", gt=0.0
    )
    torque_width_nm: float = F(
        0.2, "logistic form: angular counterpart of force_width_n at r = 0.1 m (assumed)", gt=0.0
    )


class MassDamperLaw(Section):
    mass_kg: PosVec3 = F(
        (0.5, 0.5, 0.5),
        "ros2_control admittance form M dv/dt + D v = F; small M (time constant M/D = 6 ms) keeps coasting short",
    )
    damping_ns_per_m: PosVec3 = F(
        (80.0, 80.0, 80.0), "1/alpha = 80 N·s/m: the seed's apparent damping (literature.md §3.1)"
    )
    inertia_kgm2: PosVec3 = F((0.005, 0.005, 0.005), "angular virtual inertia (r = 0.1 m scaling of mass)")
    damping_nms_per_rad: PosVec3 = F((2.5, 2.5, 2.5), "1/alpha_ang = 2.5 N·m·s/rad (the deadband law's angular gain)")


class LawConfig(Section):
    kind: Literal["deadband", "sigmoid", "mass_damper"] = F("deadband", "SPEC §3.6 eq. 10")
    deadband: DeadbandLaw = F(DeadbandLaw(), "SPEC §3.6")
    sigmoid: SigmoidLaw = F(SigmoidLaw(), "SPEC §3.6 (Finocchi comparison)")
    mass_damper: MassDamperLaw = F(MassDamperLaw(), "peers.md §1 (ros2_control admittance)")
    angular_enabled: bool = F(True, "torques map to angular velocity (SPEC §3.6)")


# --------------------------------------------------------------------------------------------
# Contact compensation and fixtures
# --------------------------------------------------------------------------------------------
class ContactConfig(Section):
    compensation: bool = F(True, "SPEC §3.5 eq. 12: F_hand_true = F_hand - F_probe")
    gate_low_n: float = F(
        0.3, "below this probe force (N) nothing is subtracted: in air the probe reads only its noise (~4 sigma "
        "of the 0.05 N/axis probe noise, twin.probe / literature.md §5.1)", ge=0.0,
    )
    gate_high_n: float = F(
        1.0, "from this probe force (N) on, the full probe force is subtracted (= fixture.engage_force_n, contact)",
        gt=0.0,
    )

    @model_validator(mode="after")
    def _check(self) -> ContactConfig:
        if self.gate_low_n >= self.gate_high_n:
            raise ValueError(f"gate_low_n ({self.gate_low_n}) must be below gate_high_n ({self.gate_high_n})")
        return self


class FixtureConfig(Section):
    kind: Literal["contact_halfspace", "plane", "line", "none"] = F(
        "contact_halfspace", "SPEC §3.7: the seed's contact-triggered half-space"
    )
    engage_force_n: float = F(
        1.0, "SPEC §3.7 threshold not given in the seed: 1 N is above probe-sensor noise (assumed)", gt=0.0
    )
    release_force_n: float = F(
        0.5, "hysteresis so the fixture does not chatter at the threshold (assumed)", ge=0.0
    )
    surface_normal_base: Vec3 = F(
        (0.0, 0.0, 1.0), "SPEC §3.7: horizontal patient surface, normal pointing up (+z of base)"
    )
    pull_release_n: float = F(
        2.0,
        "with contact compensation on, a deliberate hand pull away from the patient beyond this (N, along the "
        "surface normal) lets the probe lift although it is still in contact; 0 = the seed's fixture exactly "
        "(about 8x the z deadband; assumed)",
        ge=0.0,
    )
    pull_release_s: float = F(
        0.1, "the pull must last this long before the probe may lift (a deliberate lift is a sustained pull; "
        "it keeps noise peaks of the hand-force estimate from lifting the probe; assumed)", ge=0.0, le=2.0,
    )
    plane_point_m: Vec3 = F((0.0, 0.0, 0.0), "general plane fixture: a point on the plane (base frame)")
    plane_normal: Vec3 = F((0.0, 0.0, 1.0), "general plane fixture: normal; motion along it is removed")
    line_point_m: Vec3 = F((0.0, 0.0, 0.0), "general line fixture: a point on the line (base frame)")
    line_direction: Vec3 = F((1.0, 0.0, 0.0), "general line fixture: direction; motion is kept along it")
    line_stiffness_per_s: float = F(
        5.0, "line/plane fixtures pull back toward the constraint at this rate (1/s) (assumed)", ge=0.0
    )

    @model_validator(mode="after")
    def _check(self) -> FixtureConfig:
        if self.release_force_n >= self.engage_force_n:
            raise ValueError(
                f"release_force_n ({self.release_force_n}) must be below engage_force_n ({self.engage_force_n})"
            )
        for name in ("surface_normal_base", "plane_normal", "line_direction"):
            if math.hypot(*getattr(self, name)) < 1e-9:
                raise ValueError(f"{name} must be a non-zero vector")
        return self


# --------------------------------------------------------------------------------------------
# Safety
# --------------------------------------------------------------------------------------------
class SafetyConfig(Section):
    max_linear_speed_mps: float = F(
        0.25, "ISO 10218 reduced speed 250 mm/s, on the vector norm (literature.md §4.3)", gt=0.0, le=1.0
    )
    max_angular_speed_rps: float = F(
        1.0, "about 0.1 m/s at a 0.1 m lever; well under UR5 wrist limits (assumed)", gt=0.0, le=3.2
    )
    max_linear_accel_mps2: float = F(
        2.5, "slew limit: 0.25 m/s reached in 0.1 s, a human push onset (assumed)", gt=0.0, le=50.0
    )
    max_angular_accel_rps2: float = F(10.0, "angular slew limit: 1 rad/s in 0.1 s (assumed)", gt=0.0, le=200.0)
    stop_decel_mps2: float = F(
        10.0, "deceleration passed to speedStop once a fault has ramped the command to zero (ur_rtde's "
        "speedStop default a = 10 m/s²)", gt=0.0, le=50.0,
    )
    fault_stop_cycles: int = F(
        3, "on a fault the command ramps to zero within this many control cycles (issue 8)", ge=1, le=50
    )
    probe_force_limit_n: float = F(
        20.0,
        "clinical probe-force bound ~20 N (passive clutches 17-24 N, literature.md §4.1)",
        gt=0.0,
        le=60.0,
    )
    wrist_force_limit_n: float = F(
        150.0, "beyond any hand guiding: treat as a collision or sensor fault (assumed)", gt=0.0
    )
    wrist_stale_s: float = F(
        0.025, "stale after 2.5 periods of the 100 Hz wrist sensor (literature.md §4.5: 20-30 ms)", gt=0.0
    )
    probe_stale_s: float = F(
        0.046, "stale after 2.3 periods of the 50 Hz probe sensor (literature.md §4.5: 2-3 periods): a dropout is "
        "seen within 30 ms of the first sample that failed to come (26 ms + a control cycle; 2.5 periods gave 31 ms); "
        "the emulated bench's largest probe gap was 26 ms", gt=0.0
    )
    robot_stale_s: float = F(0.05, "robot state older than 50 ms is a stall (assumed)", gt=0.0)
    workspace_min_m: Vec3 = F((-0.8, -0.8, 0.0), "UR5 reach 0.85 m; stay above the table plane (assumed)")
    workspace_max_m: Vec3 = F((0.8, 0.8, 0.9), "UR5 reach 0.85 m (assumed)")
    probe_lost_in_contact_stops: bool = F(
        True, "losing the probe sensor while it shows contact stops the robot (latched): contact compensation, "
        "the fixture and the probe-force limit need it (fault matrix: a 50 ms probe delay while pressing reached "
        "25.5 N without this)",
    )
    require_probe: bool = F(
        False, "if true, a missing or stale probe sensor is a fault; if false it only disables contact logic"
    )
    wrist_range_n: float = F(150.0, "Robotiq FT 150 force range +-150 N per axis: a reading at it is saturated, a "
                             "fault (literature.md §4.5)", gt=0.0)
    wrist_range_nm: float = F(15.0, "Robotiq FT 150 torque range +-15 N·m per axis (saturated at it, a fault)",
                              gt=0.0)
    probe_range_n: float = F(25.0, "probe sensor force range per axis (FSE103 range not in the references; assumed "
                             "above probe_force_limit_n); a reading at it is saturated, a fault", gt=0.0)
    frozen_samples: int = F(
        3, "this many consecutive readings of a sensor, each bit-identical to the one before, while the TCP moves "
        "faster than frozen_min_speed_mps are a frozen stream, reported as stale (0 = off): a real sensor's noise "
        "and the motion change every reading (a Robotiq's 6 axes repeat by chance with p ~ 1e-11 per sample); "
        "issue 8 fault matrix: a frozen wrist reading in contact ran away, with 10 samples it reached 31 N", ge=0,
    )
    frozen_min_speed_mps: float = F(
        0.01, "the frozen-stream check runs only while the measured TCP speed is above this (a still, noise-free "
        "bench may repeat readings exactly)", ge=0.0,
    )
    frozen_check_loadcell: bool = F(
        False, "apply the frozen-stream check to a load-cell probe too: off, because a 10-bit single-axis cell "
        "(1 count ~ 0.05 N, devices.loadcell_gain_n_per_count) repeats the same count in air and at a steady "
        "press by nature; its pinned-output check (devices.loadcell_pinned_samples) stands in for it",
    )
    probe_follow_contact_n: float = F(
        5.0, "in-run load-cell cross-check (powersteer.probe_check.ProbeFollowMonitor): judged only while hands off "
        "and the wrist feels at least this force along the probe axis (a contact: above the wrist noise, 0.33 N "
        "sigma, twin.wrist.noise_std, and the compensation gate contact.gate_high_n; assumed)", gt=0.0,
    )
    probe_follow_ratio: float = F(
        0.3, "in-run load-cell cross-check: the probe sensor must show at least this fraction of the wrist's axial "
        "force (a healthy cell shows ~1; a stuck one ~0; room for the 50 Hz cell lagging the wrist; assumed)",
        gt=0.0, lt=1.0,
    )
    probe_follow_s: float = F(
        0.2, "in-run load-cell cross-check: reported when the probe has not followed the wrist for this long "
        "without a break (10 samples of a 50 Hz cell; assumed)", gt=0.0,
    )
    probe_follow_tip_moment_nm: float = F(
        0.15, "in-run load-cell cross-check without a hand-presence signal (Controller.hands_off is None): hands "
        "off is taken as the wrist wrench acting at the probe tip, its moment about the TCP below this. A hand at "
        "the grip point (frames.grip_point_tcp_m, 3 cm off the axis) pushing 5 N along the axis makes 0.15 N·m; "
        "the wrist's torque noise is 0.03 N·m per axis (twin.wrist.noise_std): 0.15 is ~3 sigma of the norm "
        "(assumed)", gt=0.0,
    )
    jump_step_n: float = F(
        3.0, "sensor jump test (bias jump, wrist/probe disagreement): a change of the residual r = wrist force "
        "(zeroed, gravity-compensated) - probe force, base frame, between two wrist samples larger than this is a "
        "step candidate (0 = test off). 6.4 sigma of the per-sample difference of the wrist noise (0.33 N x sqrt 2, "
        "twin.wrist.noise_std) and above the largest per-sample change of hands-on motion in the twin scenarios "
        "(1.8 N, circles); a hand's push onset ramps over tens of ms (max_linear_accel_mps2's source)", ge=0.0,
    )
    jump_probe_step_n: float = F(
        1.5, "sensor jump test: a change of the probe force between two wrist samples larger than this is a step "
        "candidate too (21 sigma of the per-sample difference of the 0.05 N probe noise; a touch-down moves it by up "
        "to 3.4 N per sample but moves the wrist with it, which the persistence test below sees)", ge=0.0,
    )
    jump_window_s: float = F(
        0.04, "sensor jump test: the residual is averaged over this long before and after a step candidate (4 wrist "
        "samples: the mean's noise 0.17 N per axis; the contact transient of the two sensors' different rates and "
        "latencies, <= 20 ms, is averaged out); the fault is declared at its end", gt=0.0, le=1.0,
    )
    jump_persist_n: float = F(
        2.5, "sensor jump test: the step is a fault if the residual's mean after it differs from the mean before by "
        "more than this (a touch-down moves both sensors: the residual does not move; a 10 N circling hand turns "
        "by at most ~1.3 N between the two means)", gt=0.0,
    )
    jump_probe_corrected_n: float = F(
        2.0, "sensor jump test: with a probe-force correction attached (a compliant housing, issue 7) a PROBE_JUMP "
        "must move the residual by jump_persist_n plus this: the corrected force trails a fast touch-down by up to "
        "3.7 N over the window (twin, palpation touching down at 54 mm/s); 4.5 N still flags a 5 N probe bias jump",
        ge=0.0,
    )
    jump_release_n: float = F(
        1.5, "sensor jump test: ... and the residual's mean after the step is above this; at or below it the step "
        "was the hand letting go (hands off, both sensors agree: analysis.release_force_n 1 N + the mean's noise)",
        ge=0.0,
    )
    jump_torque_nm: float = F(
        0.06, "sensor jump test: a wrist step is a fault only if, between the two means, the wrist torque changed "
        "beyond what the force change explains acting at the grip point (frames.grip_point_tcp_m) and the probe's "
        "at the TCP by more than this plus jump_grip_tol_m x the force change: a hand pulls on the handle, a bias "
        "jump of the force channels has no torque (5 N across the tool: 0.29 N·m at the sensor-to-grip lever "
        "(0.03, 0, 0.05) m). 0.06 N·m = 2.8 sigma per axis of the difference of two 4-sample means of the "
        "0.03 N·m torque noise (checked only at a candidate step)", gt=0.0,
    )
    jump_grip_tol_m: float = F(
        0.02, "sensor jump test: a hand grips within this distance of frames.grip_point_tcp_m, and the tool's "
        "inertia acts at its centre of mass (twin.tool.com_wrist_m, 7 cm from the sensor vs the grip's 5.8 cm): "
        "a force change F there has up to this x |F| more torque. Twin hand steps: 0.04 N·m for 3.5 N "
        "(palpation), 0.13 N·m for 27 N (stiff-grip); a 5 N bias jump across the tool is flagged above "
        "0.06 + 0.1 = 0.16 N·m", ge=0.0,
    )

    @model_validator(mode="after")
    def _check(self) -> SafetyConfig:
        for i, (lo, hi) in enumerate(zip(self.workspace_min_m, self.workspace_max_m, strict=True)):
            if lo >= hi:
                raise ValueError(
                    f"workspace_min_m[{i}] ({lo}) must be below workspace_max_m[{i}] ({hi})"
                )
        return self


# --------------------------------------------------------------------------------------------
# Robot
# --------------------------------------------------------------------------------------------
class RobotConfig(Section):
    generation: Literal["e-series", "cb3"] = F(
        "e-series", "protocols.md §1.6: e-Series 500 Hz RTDE, CB3 125 Hz"
    )
    host: str = F("", "robot IP address; empty = none configured (the twin is used)")
    speedl_accel_mps2: float = F(
        2.5, "acceleration passed to speedL; equals the slew limit so the robot never lags it", gt=0.0, le=50.0
    )
    home_tcp_pose: tuple[float, float, float, float, float, float] = F(
        (0.1, -0.45, 0.35, math.pi, 0.0, 0.0),
        "home: probe pointing straight down (SPEC §3.1); UR pose (x, y, z, rx, ry, rz), rotation vector "
        "(pi, 0, 0) points the tool z axis down",
    )


# --------------------------------------------------------------------------------------------
# Recording and analysis
# --------------------------------------------------------------------------------------------
class RecordConfig(Section):
    chunk_size_bytes: int = F(
        65536,
        "MCAP chunk size: 64 KiB holds ~0.1 s of the loop's ~5 topics at 500 Hz, so a killed run loses "
        "little (mcap's default 1 MiB would hold ~2 s)",
        ge=1024,
        le=64 * 1024 * 1024,
    )
    flush_interval_s: float = F(
        0.5, "flush the open chunk to the file at least this often in log time (crash safety: <= 1 s)",
        gt=0.0, le=1.0,
    )
    compression: Literal["zstd", "lz4", "none"] = F(
        "zstd", "MCAP chunk compression; zstd is what Foxglove and the mcap CLI write by default"
    )


class AnalysisConfig(Section):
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
    def _check(self) -> AnalysisConfig:
        if self.release_force_n >= self.grasp_force_n:
            raise ValueError(
                f"release_force_n ({self.release_force_n}) must be below grasp_force_n ({self.grasp_force_n})"
            )
        if self.lift_off_force_n >= self.contact_force_n:
            raise ValueError(
                f"lift_off_force_n ({self.lift_off_force_n}) must be below contact_force_n ({self.contact_force_n})"
            )
        return self


class EvaluationConfig(Section):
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
    def _check(self) -> EvaluationConfig:
        if self.tune_min_innovations <= self.tune_whiteness_lags + 1:
            raise ValueError(f"tune_min_innovations ({self.tune_min_innovations}) must exceed tune_whiteness_lags "
                             f"+ 1 ({self.tune_whiteness_lags + 1}): the whiteness test needs more samples than lags")
        if self.response_f_min_hz >= self.response_f_max_hz:
            raise ValueError(f"response_f_min_hz ({self.response_f_min_hz}) must be below response_f_max_hz "
                             f"({self.response_f_max_hz})")
        if list(self.stiffness_grid_n_per_m) != sorted(self.stiffness_grid_n_per_m):
            raise ValueError("stiffness_grid_n_per_m must be in increasing order")
        return self


# --------------------------------------------------------------------------------------------
# Digital twin (MuJoCo world, robot-controller emulation, sensor and operator models)
# --------------------------------------------------------------------------------------------
Vec6 = tuple[float, float, float, float, float, float]
PosVec6 = tuple[
    Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)],
    Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)],
]
NonNegVec6 = tuple[
    Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)],
    Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)],
]
Vec3x6 = tuple[Vec3, Vec3, Vec3, Vec3, Vec3, Vec3]


class TwinPhysicsConfig(Section):
    timestep_s: float = F(
        0.0005, "physics at 2 kHz: 4 substeps per 500 Hz control cycle (issue 3 item 2)", gt=0.0, le=0.002
    )
    gravity_mps2: float = F(9.81, "the twin's true g (SPEC §3.3 uses 9.81 m/s²)", gt=0.0, le=20.0)
    integrator: Literal["euler", "implicitfast"] = F(
        "euler",
        "MuJoCo integrator: semi-implicit Euler (joint damping implicit) is stable with the servo gains at "
        "0.5 ms (kv dt / I < 0.5) and ~2 us/step cheaper than implicitfast (measured)",
    )
    contact_timeconst_s: float = F(
        0.004,
        "MuJoCo solref time constant of the probe-phantom contact: with the elliptic cone ~70 um penetration at "
        "6 N (~85 kN/m, 28x the tissue), so the compliance is mostly the phantom's spring (the plate moves 97 % "
        "of the tip's depth); stiffer (2-3 ms) flickers on/off while sliding, 10 ms gives 0.28 mm (measured)",
        gt=0.0,
    )
    contact_impedance: float = F(
        0.9, "MuJoCo solimp d0 = dwidth of the probe-phantom contact (MuJoCo default 0.9)", gt=0.0, lt=1.0
    )
    friction_cone: Literal["pyramidal", "elliptic"] = F(
        "elliptic",
        "MuJoCo friction cone: with the pyramidal approximation the sliding probe-phantom contact vanished or "
        "carried ~0 N for single physics steps (scan, friction 0.2: 115 of 16 000 in-contact steps; noslip did "
        "not remove them); with the elliptic cone (and contact_timeconst_s 4 ms) none, at the same cost per step "
        "(measured, tests/test_twin_phantom.py)",
    )
    noslip_iterations: int = F(
        0,
        "MuJoCo noslip post-solver iterations (0 = off): not needed with the elliptic cone at the gel's friction "
        "0.2 (0 drop-outs in scan either way); at friction 0.95 the sliding contact chatters (260 single-step "
        "drop-outs of 19 500 in-contact steps) and 3 iterations leave 193; cost +0.6-1.4 us per physics step in "
        "contact on ~8 us, none out of contact (measured)",
        ge=0, le=100,
    )


class Ur5ModelConfig(Section):
    dh_d_m: Vec6 = F(
        (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823),
        "UR5 (CB3) published DH parameters d1..d6 (Universal Robots, 'DH parameters for calculations of "
        "kinematics and dynamics')",
    )
    dh_a_m: Vec6 = F((0.0, -0.425, -0.39225, 0.0, 0.0, 0.0), "UR5 published DH parameters a1..a6")
    dh_alpha_rad: Vec6 = F(
        (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0), "UR5 published DH parameters alpha1..alpha6"
    )
    link_mass_kg: PosVec6 = F(
        (3.7, 8.393, 2.275, 1.219, 1.219, 0.1879), "UR5 link masses (ur_description / UR DH page)"
    )
    link_com_m: Vec3x6 = F(
        (
            (0.0, -0.02561, 0.00193),
            (0.2125, 0.0, 0.11336),
            (0.15, 0.0, 0.0265),
            (0.0, -0.0018, 0.01634),
            (0.0, 0.0018, 0.01634),
            (0.0, 0.0, -0.001159),
        ),
        "UR5 link centres of mass in DH frame i (UR DH page)",
    )
    link_inertia_kgm2: Vec3x6 = F(
        (
            (0.0104, 0.0104, 0.0067),
            (0.0151, 0.1339, 0.1339),
            (0.0041, 0.0312, 0.0312),
            (0.0016, 0.0016, 0.0012),
            (0.0016, 0.0016, 0.0012),
            (0.0001, 0.0001, 0.00013),
        ),
        "not published by UR: solid-cylinder approximations (r = 0.06 m; upper arm / forearm along x, "
        "length a2 / a3; wrist links r = 0.045 m, l = 0.1 m), principal axes = DH frame i axes",
    )
    joint_armature_kgm2: PosVec6 = F(
        (1.5, 1.5, 1.0, 0.3, 0.3, 0.3),
        "reflected rotor inertia of ~100:1 harmonic drives (assumed; order of magnitude of UR joint motors)",
    )


class RobotEmulationConfig(Section):
    cycle_hz: float = F(
        0.0,
        "robot controller cycle; 0 = by robot.generation: 500 Hz e-Series, 125 Hz CB3 (protocols.md §1.6)",
        ge=0.0,
        le=2000.0,
    )
    joint_position_limit_rad: float = F(2 * math.pi, "UR5 joint ranges +-360 deg (UR5 CB3 manual)", gt=0.0)
    joint_speed_limit_rps: float = F(
        math.pi, "UR5 CB3 maximum joint speed 180 deg/s, all joints (UR5 CB3 technical specifications)", gt=0.0
    )
    servo_kp: PosVec6 = F(
        (160000.0, 160000.0, 80000.0, 16000.0, 16000.0, 16000.0),
        "joint position servo gain N·m/rad (assumed): TCP stiffness ~0.3 N/um at home, 10 N on the "
        "probe deflects it ~0.04 mm; servo bandwidth ~30 Hz",
    )
    servo_kv: PosVec6 = F(
        (2400.0, 2400.0, 1200.0, 120.0, 120.0, 120.0),
        "joint servo velocity gain N·m·s/rad, about critically damped with the armature (assumed)",
    )
    servo_ki_per_s: float = F(
        0.0,
        "optional integral action, Ki = kp x this (1/s); off: with it the servo hunts slowly against a "
        "frictional contact (MuJoCo friction creeps), and gravity is already compensated exactly",
        ge=0.0,
    )
    servo_integral_limit_rad: float = F(
        0.01, "anti-windup: the integrated joint error is clamped to +- this (assumed)", gt=0.0
    )
    dls_lambda_max: float = F(
        0.05,
        "damped-least-squares damping at a singularity (Nakamura & Hanafusa 1986 variable damping)",
        gt=0.0,
    )
    dls_manipulability_threshold: float = F(
        0.01,
        "DLS damping starts when sqrt(det(J Jᵀ)) drops below this (UR5 at home ~0.05, assumed)",
        gt=0.0,
    )
    protective_stop_decel_rps2: float = F(
        20.0, "joint deceleration of a protective (Cat 2) stop (assumed)", gt=0.0
    )
    max_tool_accel_mps2: float = F(
        150.0, "speedl acceleration accepted by ur_rtde: [0, 150] m/s² (protocols.md §1.8)", gt=0.0
    )
    home_q_seed_rad: Vec6 = F(
        (-1.1, -1.55, -1.2, -2.0, 1.57, -2.7),
        "initial guess for the numerical IK of robot.home_tcp_pose (upper arm up, elbow up, tool down)",
    )
    speedl_dead_cycles: int = F(
        2,
        "controller cycles between a streamed speedl/stopl reaching the twin and the cycle that acts on it; the "
        "twin's state -> command -> state round trip is 1 + this: UR Client Library issue #86 measured the RTDE "
        "round trip on a UR10e at 500 Hz as 2 or 3 cycles (4-6 ms); 2 takes the upper end",
        ge=0, le=50,
    )
    setpoint_interpolation: Literal["linear", "hold"] = F(
        "linear",
        "joint drives between controller cycles: 'linear' ramps the velocity reference (and its feed-forward) "
        "from the last cycle's value to the new one over the cycle's physics steps, as servo drives interpolate "
        "their setpoints (assumed); 'hold' steps them at the cycle, which jerks the tool for one physics step "
        "(a ~2x m·a spike in the wrist reading at every cycle, measured) that a tick-aligned sample catches",
    )
    move_tolerance_m: float = F(1e-4, "movel/movej end: TCP within this distance of the target", gt=0.0)
    move_timeout_s: float = F(30.0, "movel/movej give up (ValueError) after this much sim time", gt=0.0)


class TwinToolConfig(Section):
    mass_kg: float = F(0.48, "SPEC §3.3: housing + probe weighed 0.48 kg", gt=0.0, le=10.0)
    com_wrist_m: Vec3 = F(
        (-0.0125, -0.00033, -0.07),
        "SPEC §3.3: identified c_x, c_y in the wrist-sensor frame; c_z (not identified) assumed 7 cm "
        "along the tool (the sensor's z points back into the flange at home)",
    )
    probe_mass_kg: float = F(0.2, "linear-array probe with cable stub (assumed, typical 0.15-0.25 kg)", gt=0.0)
    probe_com_housing_m: Vec3 = F((0.0, 0.0, 0.15), "probe CoM in the housing frame (flange axes; assumed)")
    wrist_sensor_offset_m: float = F(
        0.0375, "flange to FT-150 measuring origin along the flange z axis (FT-150 height 37.5 mm)", gt=0.0
    )
    probe_sensor_pos_m: Vec3 = F(
        (0.0, 0.0, 0.08), "probe-sensor origin in the housing frame (flange axes, at the wrist sensor; assumed)"
    )
    tcp_pos_m: Vec3 = F(
        (0.0, 0.0, 0.2), "probe tip (TCP) in the housing frame: TCP offset 0.2375 m from the flange (assumed)"
    )
    handle_pos_m: Vec3 = F(
        (0.03, 0.0, 0.05), "where the sonographer's hand holds the housing, housing frame (assumed)"
    )
    probe_face_half_m: tuple[Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)]] = F(
        (0.025, 0.008), "probe footprint half-sizes x, y (a 5 cm linear array; assumed)"
    )


class PhantomConfig(Section):
    enabled: bool = F(True, "patient phantom present (scenarios may override)")
    center_xy_m: tuple[float, float] = F((0.1, -0.45), "phantom centre below the home pose (robot.home_tcp_pose)")
    surface_z_m: float = F(0.25, "rest height of the phantom surface, 10 cm below the home TCP (assumed)")
    half_size_xy_m: tuple[Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)]] = F(
        (0.15, 0.12), "phantom plate half-sizes (a 30 x 24 cm abdomen patch; assumed)"
    )
    stiffness_n_per_m: float = F(
        3000.0,
        "abdomen-like soft tissue: ~1-5 N/mm indentation stiffness under a probe (assumed; ISO/TS 15066 "
        "gives 10 N/mm for the abdomen under a hard impactor, literature.md §4.2)",
        gt=0.0,
    )
    damping_ns_per_m: float = F(30.0, "tissue damping (assumed; damping ratio ~0.6 with the plate)", ge=0.0)
    plate_mass_kg: float = F(
        0.2, "effective tissue mass moving under the probe (gravity-compensated plate; assumed)", gt=0.0
    )
    friction: float = F(0.2, "probe-skin Coulomb friction with gel (assumed)", ge=0.0)
    travel_m: float = F(0.05, "maximum indentation before the plate hits its stop (assumed)", gt=0.0)


class OperatorConfig(Section):
    stiffness_n_per_m: float = F(
        400.0, "hand stiffness while guiding: a few hundred N/m (human arm endpoint stiffness, assumed)", gt=0.0
    )
    damping_ns_per_m: float = F(20.0, "hand damping (assumed)", ge=0.0)
    torsional_stiffness_nm_per_rad: float = F(2.0, "hand torsional stiffness (assumed)", ge=0.0)
    torsional_damping_nms_per_rad: float = F(0.1, "hand torsional damping (assumed)", ge=0.0)
    max_force_n: float = F(80.0, "a hand pushes at most this hard; the spring force is clipped (assumed)", gt=0.0)
    contact_gain: float = F(
        0.5,
        "palpation/scan: extra downward push per newton of contact-force shortfall (the sonographer "
        "regulates the image; assumed)",
        ge=0.0,
    )


class CableDragConfig(Section):
    enabled: bool = F(False, "SPEC §3.3: cable drag made some orientations worse; off by default")
    force_base_n: Vec3 = F((0.0, 0.0, -0.4), "cable weight pulling on the tool, base frame (assumed)")
    lever_m: Vec3 = F((0.0, 0.0, 0.12), "where the cable pulls, housing frame (assumed)")
    torsion_nm_per_rad: float = F(0.05, "cable twist torque per rad of joint-6 rotation from home (assumed)")


class WristSensorModelConfig(Section):
    latency_s: float = F(
        0.010,
        "sample to PC: the FT-150's stream frame is 16 bytes at 19200 baud 8N1 = 8.3 ms on the wire "
        "(protocols.md §2.2), plus the URCap's relay to port 63351 (~1-2 ms, assumed)",
        ge=0.0,
    )
    noise_std: NonNegVec6 = F(
        (0.33, 0.30, 0.09, 0.03, 0.03, 0.03),
        "white noise sigma (N, N·m): 10 s at 100 Hz gives max |noise| ~1.15/1.06/0.31 N (seed §4, Fig. 18); "
        "torque 0.03 N·m as filter.wrist_torque",
    )
    bias: Vec6 = F((0.0,) * 6, "constant offset of the un-zeroed sensor (zero: reads the tool weight at rest)")
    force_resolution_n: float = F(0.01, "Robotiq ASCII/Modbus: Fx = value/100 N (protocols.md §2.2)", ge=0.0)
    torque_resolution_nm: float = F(0.001, "Robotiq: Mx = value/1000 N·m (protocols.md §2.2)", ge=0.0)
    cable: CableDragConfig = F(CableDragConfig(), "SPEC §3.3")


class CompliantHousingConfig(Section):
    gain_matrix: tuple[Vec3, Vec3, Vec3] = F(
        ((0.55, 0.30, 0.20), (-0.25, 0.45, 0.30), (0.15, -0.20, 0.80)),
        "seed Fig. 6: forces redirected between axes with wrong magnitudes (values chosen to look like it)",
    )
    play_n: NonNegVec3 = F((0.8, 0.8, 0.5), "hysteresis (backlash/play) width per axis, N (assumed)")
    creep_tau_s: float = F(0.3, "housing creep: first-order lag of the transmitted force (assumed)", ge=0.0)
    saturation_n: float = F(15.0, "soft saturation of each axis (tanh), N (assumed)", gt=0.0)
    day: int = F(
        0,
        "SPEC §4: the characterisation drifted after the probe was handled; day 0 is the values above, day N > 0 "
        "a re-seated housing drawn from the day_* spreads below (issue 7)",
        ge=0,
    )
    drift_seed: int = F(0, "seed of the day-to-day drift draws (day N uses the generator seeded [drift_seed, N])",
                        ge=0)
    day_gain_std: float = F(
        0.12, "per-day change of each gain-matrix entry (std, absolute): cross-axis coupling moves when the probe "
        "is re-seated (assumed; large enough to break a fixed map, as the seed found)", ge=0.0,
    )
    day_play_log_std: float = F(0.3, "per-day change of the play widths (std of the log factor; assumed)", ge=0.0)
    day_creep_log_std: float = F(0.3, "per-day change of the creep time constant (std of the log factor; assumed)",
                                 ge=0.0)
    day_preload_std_n: float = F(
        1.5, "per-day preload locked into the housing (std per axis, N, before the saturation; assumed)", ge=0.0
    )


class ProbeSensorModelConfig(Section):
    mode: Literal["healthy", "compliant"] = F(
        "healthy", "'compliant' reproduces the seed's hysteretic, cross-coupled housing (SPEC §4, Fig. 6)"
    )
    latency_s: float = F(0.005, "USB CDC-ACM serial (assumed)", ge=0.0)
    noise_std_n: NonNegVec3 = F((0.05, 0.05, 0.05), "as filter.probe_force (assumed)")
    bias_n: Vec3 = F((0.0, 0.0, 0.0), "constant offset of the un-zeroed probe sensor")
    compliant: CompliantHousingConfig = F(CompliantHousingConfig(), "SPEC §4")


class LoadCellModelConfig(Section):
    mode: Literal["healthy", "saturated"] = F("saturated", "SPEC §2: the seed's Honeywell Model 31 was saturated")
    rate_hz: float = F(50.0, "Arduino serial stream rate (not in the seed; assumed)", gt=0.0, le=10000.0)
    latency_s: float = F(0.005, "USB serial (assumed)", ge=0.0)
    adc_bits: int = F(10, "SPEC §2: Arduino 10-bit ADC", ge=4, le=24)
    vref_v: float = F(5.0, "Arduino Uno ADC reference 5 V (seed §3.B.2)", gt=0.0)
    sensitivity_v_per_n: float = F(0.1, "INA125 amplified load-cell output (assumed)", gt=0.0)
    noise_std_v: float = F(0.001, "amplifier noise (assumed; below one 4.9 mV ADC bit)", ge=0.0)
    healthy_rest_v: float = F(2.5, "healthy: mid-scale zero (assumed)", ge=0.0)
    saturated_rest_v: float = F(4.2, "saturated: output stuck near the top (assumed)", ge=0.0)
    saturated_compression_headroom_v: float = F(
        0.004, "SPEC §2: compression moved the output by one ADC bit (~0.005 V)", ge=0.0
    )
    saturated_tension_drop_v: float = F(0.5, "SPEC §2: tension moved the output by -0.5 V", ge=0.0)


class ScenarioParams(Section):
    circles_radius_m: float = F(0.05, "issue 3: 5 cm circles", gt=0.0)
    circles_freq_hz: float = F(0.5, "issue 3: 0.5 Hz", gt=0.0)
    circles_turns: int = F(3, "number of circles (assumed)", ge=1)
    stroke_length_m: float = F(0.2, "issue 3: 20 cm point-to-point", gt=0.0)
    stroke_duration_s: float = F(2.0, "minimum-jerk stroke duration (assumed)", gt=0.0)
    release_speed_mps: float = F(0.1, "issue 3: push to ~0.1 m/s then let go", gt=0.0)
    palpation_force_n: float = F(10.0, "issue 3: press the phantom to ~10 N", gt=0.0)
    palpation_hold_s: float = F(3.0, "hold time in contact (assumed)", gt=0.0)
    descend_speed_mps: float = F(0.03, "hand target speed toward the phantom (assumed)", gt=0.0)
    scan_length_m: float = F(0.1, "slide along the phantom (assumed)", gt=0.0)
    scan_speed_mps: float = F(0.02, "scanning speed (assumed; 1-3 cm/s is typical)", gt=0.0)
    stiff_grip_stiffness_n_per_m: float = F(3000.0, "issue 3: stiff grip 3000 N/m", gt=0.0)
    # the scripted hand's timing (a choreography, assumed; fixed so a scenario name means one motion)
    settle_s: float = F(0.5, "hold before a motion starts (assumed)", ge=0.0)
    circles_ramp_s: float = F(1.0, "circles: the hand's speed ramps up and down over this (assumed)", gt=0.0)
    stroke_hold_s: float = F(1.5, "stroke: hold at the end (assumed)", ge=0.0)
    release_ramp_s: float = F(0.5, "release: time to reach release_speed_mps (assumed)", gt=0.0)
    release_cruise_s: float = F(1.0, "release: time at release_speed_mps before letting go (assumed)", ge=0.0)
    release_coast_s: float = F(2.0, "release: hands off until the segment ends (assumed)", ge=0.0)
    stop_above_m: float = F(
        0.005, "palpation/scan: descend by position to this height above the surface, then by force (assumed)",
        ge=0.0,
    )
    press_ramp_s: float = F(0.5, "palpation/scan: contact set-point ramp (assumed)", gt=0.0)
    press_settle_s: float = F(2.0, "palpation/scan: time to reach the set-point before holding (assumed)", ge=0.0)
    lift_s: float = F(1.5, "palpation/scan: lift-off push duration (assumed)", ge=0.0)
    lift_force_n: float = F(4.0, "palpation/scan: lift-off push, N (assumed)", ge=0.0)
    letgo_s: float = F(1.0, "palpation/scan: hands off at the end (assumed)", ge=0.0)
    return_s: float = F(1.5, "tour: minimum-jerk move back over the phantom (assumed)", gt=0.0)


class RenderConfig(Section):
    width_px: int = F(640, "snapshot width", ge=16, le=4096)
    height_px: int = F(480, "snapshot height", ge=16, le=4096)


class TwinConfig(Section):
    physics: TwinPhysicsConfig = F(TwinPhysicsConfig(), "")
    ur5: Ur5ModelConfig = F(Ur5ModelConfig(), "")
    robot: RobotEmulationConfig = F(RobotEmulationConfig(), "")
    tool: TwinToolConfig = F(TwinToolConfig(), "")
    phantom: PhantomConfig = F(PhantomConfig(), "")
    operator: OperatorConfig = F(OperatorConfig(), "")
    wrist: WristSensorModelConfig = F(WristSensorModelConfig(), "")
    probe: ProbeSensorModelConfig = F(ProbeSensorModelConfig(), "")
    loadcell: LoadCellModelConfig = F(LoadCellModelConfig(), "")
    scenario: ScenarioParams = F(ScenarioParams(), "")
    render: RenderConfig = F(RenderConfig(), "")

    @model_validator(mode="after")
    def _check(self) -> TwinConfig:
        if self.tool.probe_mass_kg >= self.tool.mass_kg:
            raise ValueError(
                f"twin.tool.probe_mass_kg ({self.tool.probe_mass_kg}) must be below twin.tool.mass_kg "
                f"({self.tool.mass_kg}): the housing needs some mass"
            )
        return self


# --------------------------------------------------------------------------------------------
# Device links (wire parameters of the sensor protocols)
# --------------------------------------------------------------------------------------------
class DevicesConfig(Section):
    robotiq_stream_port: int = F(63351, "protocols.md §2.1: the Robotiq URCap streams ASCII tuples on TCP 63351",
                                 ge=1, le=65535)
    robotiq_command_port: int = F(63350, "protocols.md §2.1: the URCap accepts 'SET ZRO' on TCP 63350 "
                                  "(remote access unconfirmed)", ge=1, le=65535)
    robotiq_serial_baud: int = F(19200, "protocols.md §2.2: FT-150/300 Modbus RTU is 19200 8N1", gt=0)
    robotiq_slave_id: int = F(9, "protocols.md §2.2: the FT sensor's Modbus slave id is 9", ge=1, le=247)
    robotiq_jam_bytes: int = F(
        50, "protocols.md §2.2: stop the RTU stream with a series of 0xFF, 'for about 0.5s (50 times)'", ge=1
    )
    variense_port: str = F("/dev/ttyACM0", "SPEC §2: the FSE103 enumerates as /dev/ttyACM0 (USB CDC-ACM)")
    variense_baud: int = F(9600, "protocols.md §3: CDC-ACM, so nominal; every public client opens it at 9600", gt=0)
    variense_layout: Literal["auto", "public", "seed"] = F(
        "auto", "protocols.md §3: public 20-byte (0x0D 0x14 ...) vs the seed's 18-byte frame; which one the unit "
        "sends is unconfirmed, so detect it"
    )
    variense_discard_after_command: int = F(
        5, "protocols.md §3: frames after a 'z'/'f'/'r' command are transient; h-khalili's driver drops 5", ge=0
    )
    loadcell_baud: int = F(9600, "Arduino Serial.begin(9600), the common sketch default (assumed; not in the seed)",
                           gt=0)
    loadcell_adc_reference_v: float = F(5.0, "Arduino Uno ADC reference 5 V (seed §3.B.2)", gt=0.0)
    loadcell_adc_max_count: int = F(1023, "10-bit ADC full scale (SPEC §2)", ge=1)
    ur_dashboard_port: int = F(29999, "protocols.md §1.9: UR dashboard server (ur_rtde hard-codes it)", ge=1, le=65535)
    ur_primary_port: int = F(30001, "protocols.md §1.9: primary interface, accepts URScript", ge=1, le=65535)
    ur_secondary_port: int = F(30002, "protocols.md §1.9: secondary interface, accepts URScript", ge=1, le=65535)
    ur_realtime_port: int = F(
        30003, "protocols.md §1.8/§1.9: real-time interface; ur_rtde's ScriptClient uploads its control script here",
        ge=1, le=65535,
    )
    ur_rtde_port: int = F(30004, "protocols.md §1.1: RTDE (ur_rtde hard-codes it)", ge=1, le=65535)
    ur_connect_timeout_s: float = F(
        5.0, "deadline of each step of the UR pre-connect probe (TCP connect, dashboard banner, RTDE reply, first "
        "data package); ur_rtde's own RTDE read deadline is 2.5 s (protocols.md §1.7), so a live robot answers "
        "well within it (assumed)", gt=0.0, le=120.0,
    )
    ur_watchdog_min_hz: float = F(
        10.0, "ur_rtde setWatchdog(min_frequency=10.0) default (protocols.md §1.8): no RTDE command input for "
        "0.1 s stops the control script and the robot", gt=0.0, le=500.0,
    )
    ur_move_timeout_s: float = F(
        60.0, "URRobot.movel/movej give up (stopL, DeviceError) after this long; a calibration move of ~1 m at "
        "0.05 m/s takes 20 s (assumed)", gt=0.0,
    )
    ur_emulator_eseries_version: str = F(
        "5.11.1.108318", "URControl/PolyScope version the UR emulator reports as e-Series (the version "
        "protocols.md §1.7 tested ur_rtde 1.6.5 against)", pattern=r"^\d+\.\d+\.\d+\.\d+$",
    )
    ur_emulator_cb3_version: str = F(
        "3.15.7.106331", "URControl/PolyScope version the UR emulator reports as CB3 (protocols.md §1.7: 3.15.7)",
        pattern=r"^\d+\.\d+\.\d+\.\d+$",
    )
    ur_emulator_program_stop_decel_mps2: float = F(
        10.0, "TCP deceleration of the UR emulator when a program stops (watchdog 'stop', stopScript, dashboard "
        "stop); equals ur_rtde's speedStop default a = 10 m/s² (assumed)", gt=0.0, le=150.0,
    )
    loadcell_gain_n_per_count: float = F(
        -0.048828125,
        "healthy-cell calibration: -(5 V / 1024 counts) / (0.1 V/N amplified sensitivity, twin.loadcell, assumed); "
        "negative because compression (probe pushed into the patient) is -z along the cell's axis and raises the "
        "output (SPEC §2); calibrate on the real cell",
    )
    loadcell_offset_counts: float = F(
        512.0, "count at zero load: mid-scale 2.5 V rest of a healthy cell (twin.loadcell.healthy_rest_v, assumed)"
    )
    loadcell_stuck_max_counts: int = F(
        1, "SPEC §2: the seed's saturated cell moved by one ADC bit (~0.005 V) under compression", ge=0
    )
    loadcell_response_tolerance: float = F(
        0.3, "a usable cell's response to a known load change is within ±30 % of the calibration (assumed)",
        gt=0.0, lt=1.0,
    )
    loadcell_min_check_counts: int = F(
        10, "a response check needs an expected change of at least 10 counts to judge (assumed)", ge=2
    )
    loadcell_pinned_samples: int = F(
        50, "output at 0 or full scale for 50 samples in a row (1 s at 50 Hz) = pinned, unusable (assumed)", ge=2
    )
    robotiq_echo_timeout_s: float = F(
        1.0, "wait for the start-stream echo (11 + 8 bytes at 19200 baud take ~10 ms; assumed)", gt=0.0
    )
    robotiq_jam_settle_s: float = F(
        0.1, "pause after the 0xFF jam before flushing and writing the start command (assumed)", ge=0.0
    )
    reader_silence_timeout_s: float = F(
        1.0, "no frame for this long = a dropout: report it and reconnect (DESIGN.md's example message says "
        "2.0 s; 1.0 s is 100 wrist periods and reports within 2 s)", gt=0.0,
    )
    reader_read_timeout_s: float = F(
        0.05, "longest a reader thread blocks in one read, so stop() and commands are served quickly (assumed)",
        gt=0.0,
    )
    reader_connect_timeout_s: float = F(2.0, "TCP connect timeout (assumed)", gt=0.0)
    reader_backoff_initial_s: float = F(0.1, "first reconnect delay, doubled per failure (assumed)", gt=0.0)
    reader_backoff_max_s: float = F(2.0, "longest reconnect delay (assumed)", gt=0.0)
    reader_table_capacity: int = F(
        1024, "rows kept per sensor: ~10 s at 100 Hz, far more than one control cycle needs (assumed)", ge=2
    )
    reader_rate_window_s: float = F(1.0, "the measured rate counts frames over this window (assumed)", gt=0.0)


# --------------------------------------------------------------------------------------------
# The main job on real (or emulated) hardware: `powersteer run`
# --------------------------------------------------------------------------------------------
class RunConfig(Section):
    rate_tolerance: float = F(
        0.2, "start-up check: each sensor's measured rate within +-20 % of sensors.*_rate_hz (assumed)",
        gt=0.0, lt=1.0,
    )
    first_sample_timeout_s: float = F(
        3.0, "start-up check: each sensor's first sample within 3 s of opening it (3 reader silence periods; "
        "assumed)", gt=0.0, le=60.0,
    )
    rebias_timeout_factor: float = F(
        2.0, "the rebias must finish within this many times bias.samples at the slower sensor's rate, plus "
        "first_sample_timeout_s (assumed)", ge=1.0,
    )
    robotiq_zero: bool = F(True, "SPEC §3.1: the seed sent the Robotiq's own zero command before averaging")
    rebias_settle_timeout_s: float = F(
        1.0, "in-run rebias (r + Enter): wait at most this long for the robot to stop (below "
        "analysis.stop_speed_mps and calibration.still_angular_rps) and the inputs to be healthy before refusing; "
        "the slew-limited stop from the 0.25 m/s speed cap takes 0.1 s at safety.max_linear_accel_mps2 = "
        "2.5 m/s², this is 10x that (assumed)", gt=0.0, le=60.0,
    )
    rebias_home_tilt_deg: float = F(
        2.0, "in-run rebias without a gravity calibration (gravity.calibration_file) only within this angle of the "
        "home orientation's gravity direction: a plain average at a tilt theta builds m g 2 sin(theta/2) of the "
        "tool's weight into the offset, 0.16 N at 2 deg for the seed's 0.48 kg (SPEC §3.3): a sixth of the "
        "deadband eta_xy = 0.95 N (SPEC §3.6) and half the wrist noise sigma 0.33 N (twin.wrist.noise_std; "
        "assumed)", gt=0.0, le=90.0,
    )
    home_speed_mps: float = F(0.05, "moveL to the home pose at 5 cm/s (a slow, supervised move; assumed)",
                              gt=0.0, le=0.25)
    home_accel_mps2: float = F(0.5, "moveL acceleration to the home pose (assumed)", gt=0.0, le=5.0)
    status_interval_s: float = F(0.25, "live status line on stderr 4 times per second (assumed)", gt=0.0)
    phase_lock: bool = F(
        True, "nudge the loop's deadlines so that wrist samples arrive just before a cycle (fixed rate kept; "
        "cuts the sample-to-command latency, SPEC §3.4 upsampling)",
    )
    phase_lead_s: float = F(
        0.0004, "phase lock target: a wrist sample arrives this long before the next deadline (covers thread "
        "wake-up jitter of ~0.1 ms; assumed)", ge=0.0,
    )
    phase_gain: float = F(
        0.1, "phase lock: fraction of the phase error corrected per wrist sample (a slow first-order loop; "
        "assumed)", gt=0.0, le=1.0,
    )
    probe_check: Literal["refuse", "warn", "off"] = F(
        "refuse", "start-up press check of a load-cell probe (issue 18; powersteer.probe_check): the robot presses "
        "the probe on the surface below home (hands off) with the wrist sensor as the reference; a cell that does "
        "not respond (stuck: the seed's saturated cell moved one ADC bit, SPEC §2) blinds the contact "
        "compensation, the contact fixture and safety.probe_force_limit_n, so the run refuses to arm ('warn': it "
        "says so and arms; 'off': no press)",
    )
    probe_press_force_n: float = F(
        10.0, "press check: the guarded press stops when the wrist feels this force along the probe axis (the "
        "palpation force, twin.scenario.palpation_force_n; 200 counts of a healthy cell, "
        "devices.loadcell_gain_n_per_count)", gt=0.0, le=40.0,
    )
    probe_press_speed_mps: float = F(
        0.01, "press check: descent speed along the probe axis; at 1 cm/s a 20 ms sensing-and-stop delay adds "
        "0.2 mm, 0.6 N on a 3000 N/m phantom (twin.phantom.stiffness_n_per_m; press on a phantom or foam, not a "
        "hard table; assumed)", gt=0.0, le=0.05,
    )
    probe_press_travel_m: float = F(
        0.12, "press check: the probe descends at most this far; nothing felt by then is 'no press' (home is "
        "10 cm above the phantom surface, twin.phantom.surface_z_m; assumed)", gt=0.0, le=0.5,
    )
    probe_press_baseline_s: float = F(
        0.5, "press check: hands-off readings averaged before the press (25 samples of a 50 Hz cell; assumed)",
        gt=0.0,
    )
    probe_press_hold_s: float = F(
        0.5, "press check: readings under the press compared with the baseline "
        "(LoadCellHealth.check_response; 25 samples of a 50 Hz cell; assumed)", gt=0.0,
    )
    probe_press_timeout_s: float = F(
        20.0, "press check by hand (powersteer check probe without --robot): wait this long for the operator's "
        "press (assumed)", gt=0.0,
    )


# --------------------------------------------------------------------------------------------
# Probe-force correction (SPEC §4; issue 7)
# --------------------------------------------------------------------------------------------
class ProbeNetworkConfig(Section):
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
    def _check(self) -> ProbeNetworkConfig:
        if self.train_fraction + self.validation_fraction >= 1.0:
            raise ValueError(
                f"train_fraction + validation_fraction ({self.train_fraction} + {self.validation_fraction}) must "
                "be below 1 so that some samples are left for the test split"
            )
        return self


class ProbeLinearConfig(Section):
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


class ProbeCollectConfig(Section):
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
    def _check(self) -> ProbeCollectConfig:
        if self.min_force_n >= self.max_force_n:
            raise ValueError(f"min_force_n ({self.min_force_n}) must be below max_force_n ({self.max_force_n})")
        for name in ("rise_s", "fast_rise_s", "hold_s", "rest_s"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name} = ({lo}, {hi}): the first (shortest) must not exceed the second")
        return self


class ProbeOnlineConfig(Section):
    enabled: bool = F(
        False, "re-fit a linear_hysteresis correction online in the live controller (RLS with "
        "probe_correction.linear.forgetting) from the wrist sensor while the hand is off the tool (issue 7)",
    )
    hands_off: Literal["agreement", "external"] = F(
        "agreement", "when the wrist sensor is a valid reference: 'agreement' = the filtered, contact-compensated "
        "hand force is below probe_correction.linear.reference_hands_off_n (the wrist reads what the corrected "
        "probe reads, within its noise); 'external' = only while a hands-off signal says so "
        "(Controller.hands_off, e.g. a hand-presence sensor; on the twin its grip state)",
    )


class ProbeCorrectionConfig(Section):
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
    online: ProbeOnlineConfig = F(ProbeOnlineConfig(), "issue 7: the online re-fit in the live controller")
    network: ProbeNetworkConfig = F(ProbeNetworkConfig(), "SPEC §4")
    linear: ProbeLinearConfig = F(ProbeLinearConfig(), "issue 7")
    collect: ProbeCollectConfig = F(ProbeCollectConfig(), "SPEC §4: the paired data")


class FaultsConfig(Section):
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


class Config(Section):
    """The root of the schema: every parameter of powersteer."""

    control: ControlConfig = F(ControlConfig(), "")
    sensors: SensorRates = F(SensorRates(), "")
    bias: BiasConfig = F(BiasConfig(), "")
    frames: FramesConfig = F(FramesConfig(), "")
    gravity: GravityConfig = F(GravityConfig(), "")
    calibration: CalibrationConfig = F(CalibrationConfig(), "powersteer calibrate (SPEC §3.1, §3.3)")
    filter: FilterConfig = F(FilterConfig(), "")
    law: LawConfig = F(LawConfig(), "")
    contact: ContactConfig = F(ContactConfig(), "")
    fixture: FixtureConfig = F(FixtureConfig(), "")
    safety: SafetyConfig = F(SafetyConfig(), "")
    robot: RobotConfig = F(RobotConfig(), "")
    twin: TwinConfig = F(TwinConfig(), "the MuJoCo digital twin (issue 3)")
    record: RecordConfig = F(RecordConfig(), "")
    analysis: AnalysisConfig = F(AnalysisConfig(), "")
    evaluation: EvaluationConfig = F(EvaluationConfig(), "powersteer bench / tune (issue 6)")
    devices: DevicesConfig = F(DevicesConfig(), "sensor link wire parameters (protocols.md)")
    probe_correction: ProbeCorrectionConfig = F(ProbeCorrectionConfig(), "probe-force correction (SPEC §4, issue 7)")
    run: RunConfig = F(RunConfig(), "powersteer run: start-up checks, home move, loop timing")
    faults: FaultsConfig = F(FaultsConfig(), "fault injection and the fault matrix (issue 8)")


# --------------------------------------------------------------------------------------------
# Loading, overriding, printing
# --------------------------------------------------------------------------------------------
def _constraint_text(model: type[BaseModel], loc: tuple[Any, ...]) -> str:
    """Describe what a field allows (ge/le/gt/lt, literals), walking ``loc`` through nested models."""
    cls: Any = model
    info = None
    for part in loc:
        if isinstance(part, int):
            continue
        if not (isinstance(cls, type) and issubclass(cls, BaseModel)) or part not in cls.model_fields:
            break
        info = cls.model_fields[part]
        cls = info.annotation
    if info is None:
        return ""
    bits = []
    for m in info.metadata:
        for attr, sym in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
            v = getattr(m, attr, None)
            if v is not None:
                bits.append(f"{sym} {v}")
    return ("allowed: " + ", ".join(bits)) if bits else ""


def _format_errors(err: ValidationError, origin: str) -> str:
    lines = []
    for e in err.errors():
        loc = tuple(e["loc"])
        key = ".".join(str(p) for p in loc) or "(root)"
        value = e.get("input")
        allowed = _constraint_text(Config, loc)
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key (check its spelling against 'powersteer config show')"
        line = f"{key} = {value!r}: {msg}"
        if allowed:
            line += f" ({allowed})"
        lines.append(line)
    return f"invalid configuration in {origin}:\n  " + "\n  ".join(lines)


def _parse_value(text: str) -> Any:
    """Parse a --set value as a TOML value; bare words become strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Apply ``dotted.key=value`` strings to a nested dict (in place; also returned)."""
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected dotted.key=value, for example --set law.kind=sigmoid")
        key, text = item.split("=", 1)
        parts = [p for p in key.strip().split(".") if p]
        if not parts:
            raise ConfigError(f"--set {item!r}: empty key")
        node = data
        for p in parts[:-1]:
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ConfigError(f"--set {item!r}: {p} is a value, not a section")
            node = nxt
        node[parts[-1]] = _parse_value(text.strip())
    return data


def config_from_dict(data: Mapping[str, Any], origin: str = "configuration") -> Config:
    try:
        return Config.model_validate(dict(data))
    except ValidationError as err:
        raise ConfigError(_format_errors(err, origin)) from None


def load_config(path: str | Path | None = None, overrides: Iterable[str] = ()) -> Config:
    """Defaults, then the TOML file (if any), then the ``--set`` overrides; validated."""
    data: dict[str, Any] = {}
    origin = "defaults"
    if path:
        p = Path(path)
        if p.suffix.lower() != ".toml":
            raise ConfigError(f"{p}: configuration files are TOML; give a file ending in .toml")
        if not p.is_file():
            raise ConfigError(f"{p}: no such configuration file")
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{p}: not valid TOML: {exc}") from None
        except UnicodeDecodeError:
            raise ConfigError(f"{p}: not a UTF-8 text file") from None
        origin = str(p)
    overrides = list(overrides)
    if overrides:
        apply_overrides(data, overrides)
        origin += " with --set " + " ".join(overrides)
    return config_from_dict(data, origin)


def field_source(model: type[BaseModel], name: str) -> str:
    extra = model.model_fields[name].json_schema_extra
    return str(extra.get("source", "")) if isinstance(extra, dict) else ""


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v) or math.isnan(v):
            return ("-" if v < 0 else "") + ("inf" if math.isinf(v) else "nan")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dump_toml(cfg: BaseModel) -> str:
    """The effective configuration as TOML: every key, each with its default's source as a comment."""
    out: list[str] = ["# powersteer effective configuration (every key; '#' lines give each default's source)"]

    def emit(model: BaseModel, prefix: str) -> None:
        cls = type(model)
        scalars, sections = [], []
        for name in cls.model_fields:
            val = getattr(model, name)
            (sections if isinstance(val, BaseModel) else scalars).append((name, val))
        if scalars:
            out.append("")
            out.append(f"[{prefix}]")
            for name, val in scalars:
                src = field_source(cls, name)
                if src:
                    out.append(f"# {src}")
                out.append(f"{name} = {_toml_value(val)}")
        for name, val in sections:
            emit(val, f"{prefix}.{name}" if prefix else name)

    emit(cfg, "")
    return "\n".join(out) + "\n"
