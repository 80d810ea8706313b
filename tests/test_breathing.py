"""The breathing patient (issue 13): the twin's waveform and tissue law, the contact-force hold and the respiratory
gate on a plant written here, and one twin run of the hold on a tilted breathing phantom."""

from __future__ import annotations

import math

import numpy as np
import pytest

from powersteer.config import Config, load_config
from powersteer.core.force_hold import ForceHold, HoldParams, RespiratoryGate
from powersteer.core.schema import ConfigError
from powersteer.twin.breathing import BreathingMotion, BreathingParams, tissue_force, tissue_stiffness

QUIET = dict(deep_breath_at_s=-1.0, cough_at_s=-1.0)


def _motion(seed: int = 0, **kw) -> BreathingMotion:
    m = BreathingMotion(BreathingParams(**kw), np.random.default_rng(seed))
    m.set_events_origin(0.0)
    return m


def test_lujan_waveform_shape_and_velocity():
    m = _motion(period_cv=0.0, amplitude_cv=0.0, start_phase=0.0, **QUIET)
    T = 4.0
    h0, _, ph0, gate0 = m.state(0.0)
    hpk, vpk, phpk, gatepk = m.state(T / 2)
    assert h0 == pytest.approx(0.0, abs=1e-12) and ph0 == pytest.approx(0.0) and gate0
    assert hpk == pytest.approx(0.010) and vpk == pytest.approx(0.0, abs=1e-9) and phpk == pytest.approx(0.5)
    assert not gatepk
    # n = 2: a flat end-exhale plateau: below 5 % of the amplitude within 0.15 of a cycle
    assert m.state(0.15 * T)[0] < 0.05 * 0.010
    # the velocity is the displacement's derivative
    for t in (0.7, 1.3, 2.9, 3.6):
        num = (m.state(t + 1e-6)[0] - m.state(t - 1e-6)[0]) / 2e-6
        assert m.state(t)[1] == pytest.approx(num, rel=1e-4, abs=1e-9)


def test_variability_is_seeded_and_continuous():
    a, b, c = _motion(3, **QUIET), _motion(3, **QUIET), _motion(4, **QUIET)
    ts = np.arange(0.0, 120.0, 0.002)
    ha = np.array([a.state(t)[0] for t in ts])
    hb = np.array([b.state(t)[0] for t in ts])
    hc = np.array([c.state(t)[0] for t in ts])
    assert np.array_equal(ha, hb) and not np.array_equal(ha, hc)
    assert np.max(np.abs(np.diff(ha))) < 0.010 * 2 * math.pi / 4.0 * 0.002 * 3   # no jump between breaths
    periods = np.diff(a._starts)
    assert abs(periods.mean() - 4.0) < 0.3 and 0.05 < periods.std() / 4.0 < 0.16
    amps = np.array(a._A)
    assert 0.05 < amps.std() / 0.010 < 0.16


def test_events_deep_breath_cough_shift():
    p = dict(period_cv=0.0, amplitude_cv=0.0, start_phase=0.0)
    deep = _motion(deep_breath_at_s=5.0, cough_at_s=-1.0, **p)
    assert deep.state(8.0 + 2.0)[0] == pytest.approx(0.020)          # the breath starting at 8 s: 2x
    assert deep.state(4.0 + 2.0)[0] == pytest.approx(0.010)
    cough = _motion(deep_breath_at_s=-1.0, cough_at_s=8.0, **p)       # at 8 s the breath is at end-exhale
    calm = _motion(deep_breath_at_s=-1.0, cough_at_s=-1.0, **p)
    assert cough.state(8.3)[0] - calm.state(8.3)[0] == pytest.approx(0.015, abs=1e-9)   # 15 mm in 0.3 s
    assert cough.state(8.81)[0] - calm.state(8.81)[0] == pytest.approx(0.0, abs=1e-9)
    shift = _motion(deep_breath_at_s=-1.0, cough_at_s=-1.0, shift_at_s=8.0, **p)
    assert shift.state(8.5)[0] - calm.state(8.5)[0] == pytest.approx(0.005, abs=1e-9)   # half-way in 0.5 s
    assert shift.state(9.0)[0] - calm.state(9.0)[0] == pytest.approx(0.010, abs=1e-9)   # 10 mm in 1 s, kept
    assert shift.state(12.3)[0] - calm.state(12.3)[0] == pytest.approx(0.010, abs=1e-9)


def test_tissue_stiffens_from_1500_to_6000_n_per_m_at_15_mm():
    p = BreathingParams()
    assert tissue_stiffness(p, 0.0) == pytest.approx(1500.0)
    assert tissue_stiffness(p, 0.015) == pytest.approx(6000.0)
    for d in (0.002, 0.008, 0.014):
        assert (tissue_force(p, d + 1e-7) - tissue_force(p, d - 1e-7)) / 2e-7 == pytest.approx(
            tissue_stiffness(p, d), rel=1e-5)
    with pytest.raises(ConfigError, match="stiffness_15mm"):
        load_config(None, ["twin.phantom.breathing.stiffness_15mm_n_per_m=1000"])


# ---------------------------------------------------------------------------------------------- the hold
class Plant:
    """A probe on a vertical axis against breathing tissue: the commanded normal speed acts after a delay of
    ``delay`` cycles and a first-order lag; the force is sampled at 50 Hz and held (the probe sensor)."""

    def __init__(self, k: float = 2500.0, dt: float = 0.002, delay: int = 4) -> None:
        self.k, self.dt = k, dt
        self.x = 0.0
        self.v = 0.0
        self.queue = [0.0] * delay
        self.f_meas = 0.0
        self.n = 0

    def step(self, vz: float, s: float) -> float:
        self.queue.append(vz)
        target = self.queue.pop(0)
        self.v += (target - self.v) * (1.0 - math.exp(-self.dt / 0.008))
        self.x += self.v * self.dt
        f = max(self.k * (s - self.x), 0.0)
        if self.n % 10 == 0:
            self.f_meas = f
        self.n += 1
        return f


def _run_hold(p: HoldParams, surface, seconds: float, f0: float = 10.0, limit: float = 20.0, mode: str = "force"):
    hold = ForceHold(p, (0.0, 0.0, 1.0), 1.0, 0.5, limit, 0.002)
    plant = Plant()
    s0 = surface(0.0)
    plant.x = s0 - f0 / plant.k
    plant.f_meas = f0
    fs, ts = [], []
    for i in range(int(seconds / 0.002)):
        t = i * 0.002
        v = [0.0] * 6
        if mode == "force":
            v = hold.apply(v, [0.0, 0.0, plant.x], [0.0, 0.0, plant.v], 0.002, [0.0, 0.0, plant.f_meas],
                           None, [0.0, 0.0, 0.0], t)
        fs.append(plant.step(v[2], surface(t)))
        ts.append(t)
    return hold, np.array(ts), np.array(fs)


def _breathing(t: float) -> float:
    return 0.010 * math.sin(math.pi * t / 4.0) ** 4


def test_force_hold_regulates_against_breathing_where_the_pose_hold_swings():
    hold, t, f = _run_hold(HoldParams(mode="force"), _breathing, 24.0)
    _, _, f_pose = _run_hold(HoldParams(), _breathing, 24.0, mode="pose")
    late = t > 8.0
    err = f[late] - hold.target_n
    assert hold.target_n == pytest.approx(10.0, abs=0.1)
    assert np.sqrt(np.mean(err ** 2)) < 0.3 and np.max(np.abs(err)) < 1.0
    assert np.ptp(f_pose[late]) > 20.0          # stiffness x excursion: 2500 N/m x 10 mm
    assert f[late].min() > 5.0                  # no lift-off


def test_force_hold_backs_off_at_the_limit_when_the_patient_rises():
    # a patient rising 40 mm in 2 s into the held probe: the force stays within the limit + 10 %
    _, t, f = _run_hold(HoldParams(mode="force"), lambda t: min(t, 2.0) * 0.02, 4.0, f0=15.0)
    assert f.max() <= 22.0


def test_lift_off_reapproaches_at_the_limited_speed():
    p = HoldParams(mode="force")
    hold, t, f = _run_hold(p, lambda t: 0.0 if t < 1.0 else -0.05, 4.0)   # the surface drops 50 mm at once
    assert hold.lift_off
    assert hold.in_contact is False and f[-1] == 0.0
    # after the grace the probe approaches at reapproach_speed_mps
    v = hold.apply([0.0] * 6, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.002, [0.0, 0.0, 0.0], None, [0.0] * 3, 10.0)
    assert v[2] == pytest.approx(-p.reapproach_speed_mps)


def test_relief_after_a_fault_from_the_wrist_when_the_probe_is_blind():
    hold = ForceHold(HoldParams(mode="force"), (0.0, 0.0, 1.0), 1.0, 0.5, 20.0, 0.002)
    hold.apply([0.0] * 6, [0.0, 0.0, 0.0], [0.0] * 3, 0.002, [0.0, 0.0, 10.0], [0.0, 0.0, 10.0], [0.0] * 3, 0.0)
    assert hold.holding
    assert hold.relief([0.0] * 6, None, [0.0, 0.0, 12.0], 0.002, True) is None
    out = None
    for _ in range(100):   # the wrist's filter settles on 30 N
        out = hold.relief([0.0] * 6, None, [0.0, 0.0, 30.0], 0.002, True)
    assert out is not None and out[2] > 0.05 and out[0] == 0.0 and out[1] == 0.0
    assert hold.blind


def test_pressing_sets_the_target_and_letting_go_holds_it():
    p = HoldParams(mode="force")
    hold = ForceHold(p, (0.0, 0.0, 1.0), 1.0, 0.5, 20.0, 0.002)
    x, k = 0.0, 2500.0
    for i in range(3000):
        f = k * max(0.0 - x, 0.0) + 2.0
        hand = [0.0, 0.0, -3.0] if i < 1500 else [0.0, 0.0, 0.0]
        v = hold.apply([0.0, 0.0, -0.002 if i < 1500 else 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, x], [0.0] * 3, 0.002,
                       [0.0, 0.0, f], None, hand, i * 0.002)
        x += v[2] * 0.002
        if i == 1499:
            f_letgo = f
    assert hold.target_n == pytest.approx(f_letgo, rel=0.1) and f_letgo > 8.0
    assert k * -x + 2.0 == pytest.approx(hold.target_n, abs=0.2)


def test_respiratory_gate_on_a_breathing_signal():
    g = RespiratoryGate(HoldParams(), 0.002)
    errs, opens = [], []
    dt, T = 0.002, 4.0
    prev = False
    for i in range(int(40.0 / dt)):
        t = i * dt
        g.update(t, 0.25 + 0.010 * math.sin(math.pi * t / T) ** 4, dt)
        if t > 12.0 and g.phase is not None:
            errs.append((g.phase - (t / T) % 1.0 + 0.5) % 1.0 - 0.5)
        if g.gate and not prev and t > 12.0:
            opens.append(t)
        prev = g.gate
    assert g.period == pytest.approx(T, rel=0.01) and g.mean_period == pytest.approx(T, rel=0.01)
    assert np.sqrt(np.mean(np.square(errs))) < 0.01
    # the gate opens 0.15 of a cycle before each end-exhale (t = 4 k), within 20 ms
    assert len(opens) == 7
    for t_open in opens:
        true = (round((t_open + 0.6) / T) * T) - 0.15 * T
        assert abs(t_open - true) < 0.02


def _gate_on_twin_waveform(seed: int, wander_m: float, **breathing):
    """The gate on the twin's seeded waveform (10 % period and amplitude variability) plus a slow wander of the
    surface estimate (the force hold's residue): the phase error and each true gate opening's timing error."""
    m = _motion(seed, **breathing)
    g = RespiratoryGate(HoldParams(), 0.01)
    rng = np.random.default_rng(seed)
    w, dt = 0.0, 0.01
    ts = np.arange(0.0, 60.0, dt)
    ph_est, ph_true, g_est, g_true = [], [], [], []
    for t in ts:
        h, _, ph, gate = m.state(t)
        w += 0.2 * (wander_m * rng.standard_normal() - w)     # ~0.5 s correlated wander
        g.update(t, 0.30 + h + w, dt)
        ph_est.append(np.nan if g.phase is None else g.phase)
        ph_true.append(ph)
        g_est.append(g.gate)
        g_true.append(gate)
    ph_est, ph_true = np.array(ph_est), np.array(ph_true)
    g_est, g_true = np.array(g_est), np.array(g_true)
    late = ts > 12.0
    d = ((ph_est - ph_true + 0.5) % 1.0 - 0.5)[late]
    up_true = ts[1:][g_true[1:] & ~g_true[:-1] & late[1:]]
    up_est = ts[1:][g_est[1:] & ~g_est[:-1]]
    errs = [up_est[np.argmin(np.abs(up_est - a))] - a for a in up_true]
    return np.sqrt(np.nanmean(d ** 2)), np.isfinite(d).mean(), np.array(errs), m


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_respiratory_gate_on_irregular_breathing_with_a_wandering_estimate(seed):
    # the twin's irregular breathing, the surface estimate wandering ~0.5 mm (as on the twin's plateau): the
    # issue's bounds (phase RMS <= 0.1 of a cycle, the gate opening within 150 ms of the true end-exhale's)
    rms, tracked, errs, _ = _gate_on_twin_waveform(seed, 0.0005, **QUIET)
    assert tracked > 0.99
    assert rms <= 0.05
    assert len(errs) >= 10 and np.max(np.abs(errs)) <= 0.150


def test_respiratory_gate_is_not_thrown_by_a_cough_on_a_breath():
    # a cough (15 mm in 0.3 s) on the rise of a breath is a spike, not a breath: the next openings stay in time
    m0 = _motion(0, **QUIET)
    starts = [s for s in m0.end_exhale_times(20.0, 40.0)]
    at = starts[0] + 0.4 * m0._T[m0._starts.index(starts[0])]          # mid-inhale of a breath
    rms, _, errs, m = _gate_on_twin_waveform(0, 0.0002, deep_breath_at_s=-1.0, cough_at_s=at)
    assert rms <= 0.06
    assert np.max(np.abs(errs)) <= 0.100     # (without the spike's foot: -150 ms; without the peak: -3.2 s)


def test_respiratory_gate_stays_closed_without_breathing():
    g = RespiratoryGate(HoldParams(), 0.01)
    rng = np.random.default_rng(0)
    for i in range(3000):      # 30 s of a still patient: the estimate wanders 0.3 mm
        g.update(i * 0.01, 0.25 + 0.0003 * rng.standard_normal(), 0.01)
        assert g.phase is None and not g.gate


def test_normal_estimate_settles_on_the_slow_low_pass_and_still_follows_a_turning_surface():
    p = HoldParams(mode="force")
    hold = ForceHold(p, (0.0, 0.0, 1.0), 1.0, 0.5, 20.0, 0.002)
    rng = np.random.default_rng(0)
    dt, f_meas = 0.002, None

    def n_true(t):            # tilted 10 deg about x, then turning 10 deg more about x over 2 s from t = 20 s
        a = math.radians(10.0 + 10.0 * min(max((t - 20.0) / 2.0, 0.0), 1.0))
        return np.array([0.0, math.sin(a), math.cos(a)])

    err, err_fast = [], []
    for i in range(int(26.0 / dt)):
        t = i * dt
        if i % 10 == 0:        # the 50 Hz probe, 0.1 N of noise across the normal (0.6 deg)
            n = n_true(t)
            f_meas = 10.0 * n + np.cross(n, rng.normal(0.0, 0.1, 3))
        hold.apply([0.0] * 6, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], dt, list(f_meas), None, [0.0] * 3, t)
        n = n_true(t)
        err.append(math.degrees(math.acos(min(float(np.dot(hold.normal, n)), 1.0))))
        err_fast.append(math.degrees(math.acos(min(float(np.dot(hold._normal_fast, n)), 1.0))))
    err, err_fast = np.array(err), np.array(err_fast)
    t = np.arange(len(err)) * dt
    settled = (t > 12.0) & (t < 20.0)
    assert err[(t > 2.0) & (t < 3.0)].max() < 3.0                     # left the vertical fallback at once
    assert np.sqrt(np.mean(err[settled] ** 2)) < 0.6 * np.sqrt(np.mean(err_fast[settled] ** 2))
    assert err[settled].max() < 0.15
    assert err[(t > 21.0) & (t < 23.0)].max() < p.normal_agree_deg + 2.5   # follows the turn (5 deg/s)
    assert err[t > 25.0].max() < p.normal_agree_deg


# ---------------------------------------------------------------------------------------------- the twin
def test_the_twin_phantom_follows_the_breathing_without_contact():
    from powersteer.twin import Twin

    cfg = Config()
    tw = Twin(cfg, scenario="breathing-hold", seed=0)
    assert tw.breathing is not None and Twin(cfg, scenario="palpation", seed=0).breathing is None
    errs = []
    for _ in range(1500):
        tw.advance(0.002)
        tr = tw.truth_record()
        errs.append(tr["phantom_surface_z"] - cfg.twin.phantom.surface_z_m - tr["breath_surface_m"])
    assert np.max(np.abs(errs[250:])) < 0.0005
    tw.close()


@pytest.fixture(scope="module")
def curved_hold(tmp_path_factory):
    from powersteer.session.twin import run_twin

    cfg = load_config(None, ["fixture.hold.mode=force", "twin.phantom.shape=cylinder", "twin.phantom.tilt_deg=25",
                             "twin.scenario.breathing_hold_s=13", "bias.samples=300",
                             "twin.phantom.breathing.deep_breath_at_s=-1",
                             "twin.phantom.breathing.cough_at_s=-1"])
    return run_twin(cfg, "breathing-hold", seed=1, out_dir=tmp_path_factory.mktemp("curved"), plots=False,
                    snapshot=False)


def test_force_hold_on_a_tilted_curved_breathing_phantom(curved_hold):
    # the cylinder (r 15 cm) tilted 25 deg: the hardest normal of the phantoms
    b = curved_hold["breathing"]
    assert b["contact_force_target_n"] > 7.0
    assert b["contact_force_error_rms_n"] <= 0.3 and b["contact_force_error_max_n"] <= 1.0
    assert b["lift_off_events"] == 0 and b["probe_force_max_n"] <= 20.0
    assert b["normal_error_max_deg"] <= 3.0
    assert abs(b["normal_tracking_phase_lag_deg"]) <= 5.0
    assert curved_hold["metrics"]["safety_events"] == {}


def test_respiratory_gate_on_the_twin(curved_hold):
    # the gate from the hold's own signals against the twin's truth: the bounds
    b = curved_hold["breathing"]
    assert b["breathing_phase_error_rms"] is not None and b["breathing_phase_error_rms"] <= 0.10
    assert b["gate_timing_error_ms"] is not None and abs(b["gate_timing_error_ms"]) <= 150.0
