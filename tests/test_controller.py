"""The composed controller: physics-consistent synthetic inputs, known answers, faults, determinism."""

import math

import numpy as np
import pytest

from powersteer.config import Config, load_config
from powersteer.core.controller import Controller
from powersteer.core.frames import rotvec_to_matrix
from powersteer.core.gravity import TenParamGravityModel
from powersteer.core.types import ProbeSample, Reason, RobotState, WrenchSample

DT = 0.002  # 500 Hz control


class Bench:
    """Feeds a controller like a loop would: 500 Hz cycles, 100 Hz wrist, 50 Hz probe samples."""

    def __init__(self, cfg: Config, pose=None, raw_bias=None, tool=None):
        self.cfg = cfg
        self.ctl = Controller(cfg.controller_params())
        self.pose = np.array(pose if pose is not None else cfg.robot.home_tcp_pose, dtype=float)
        self.raw_bias = np.zeros(6) if raw_bias is None else np.asarray(raw_bias, float)
        # the true tool: what a raw (un-zeroed) sensor feels from its weight
        self.tool = tool or TenParamGravityModel(cfg.gravity.mass_kg, cfg.gravity.com_m, g=cfg.gravity.g_mps2)
        self.t = 0.0
        self.k = 0
        self.ws = None
        self.ps = None

    def R_wrist(self):
        return self.ctl.wrist_mount.base_R_sensor(rotvec_to_matrix(self.pose[3:]))

    def R_probe(self):
        return self.ctl.probe_mount.base_R_sensor(rotvec_to_matrix(self.pose[3:]))

    def wrist_reading(self, hand_force_grip_base, probe_force_base):
        """Raw wrist reading for a hand force at the grip point and a patient force at the TCP."""
        base_R_tcp = rotvec_to_matrix(self.pose[3:])
        origin = base_R_tcp @ np.array(self.cfg.frames.wrist_origin_tcp_m)
        grip = base_R_tcp @ np.array(self.cfg.frames.grip_point_tcp_m)
        f = hand_force_grip_base + probe_force_base
        tau = np.cross(grip - origin, hand_force_grip_base) + np.cross(-origin, probe_force_base)
        R = self.R_wrist()
        ext_sensor = np.concatenate([R.T @ f, R.T @ tau])
        return self.raw_bias + self.tool.expected_wrench(R) + ext_sensor

    def step(self, hand=(0, 0, 0), probe=(0, 0, 0), noise=None, wrist=True, probe_on=True, nan=False,
             probe_noise=(0.0, 0.0, 0.0)):
        self.t += DT
        hand = np.asarray(hand, float)
        probe = np.asarray(probe, float)
        if wrist and self.k % 5 == 0:
            w = self.wrist_reading(hand, probe)
            if noise is not None:
                w = w + noise.normal(0, [0.3, 0.3, 0.08, 0.03, 0.03, 0.03])
            if nan:
                w[2] = float("nan")
            self.ws = WrenchSample(self.t, self.k, w)
        if probe_on and self.k % 10 == 0:
            self.ps = ProbeSample(self.t, self.k, self.R_probe().T @ (probe + np.asarray(probe_noise, float)))
        self.k += 1
        rs = RobotState(self.t, self.pose.copy(), np.zeros(6))
        return self.ctl.update(self.t, rs, self.ws, self.ps)

    def run(self, seconds, **kw):
        cmd = None
        for _ in range(int(round(seconds / DT))):
            cmd = self.step(**kw)
        return cmd

    def rebias(self, samples=100):
        self.ctl.start_rebias(samples)
        while self.ctl.rebiasing:
            self.step()
        assert self.ctl.last_rebias.applied, self.ctl.last_rebias.message
        assert self.ctl.arm()


def test_not_armed_commands_zero_with_reason():
    b = Bench(Config())
    cmd = b.run(0.2, hand=(8, 0, 0))
    assert not cmd.twist_base.any()
    assert Reason.NOT_ARMED in cmd.reasons


def test_push_at_grip_gives_the_seed_law_speed_without_rotation():
    b = Bench(Config())
    b.rebias()
    cmd = b.run(2.0, hand=(5.0, 0, 0))
    v = cmd.twist_base
    assert v[0] == pytest.approx(0.0125 * (5 - 0.95), rel=1e-6)
    assert np.allclose(v[1:], 0.0, atol=1e-9)


@pytest.mark.parametrize("axis, eta", [(1, 0.95), (2, 0.25)])
def test_each_axis_uses_its_deadband(axis, eta):
    b = Bench(Config())
    b.rebias()
    hand = np.zeros(3)
    hand[axis] = -4.0
    v = b.run(2.0, hand=hand).twist_base
    assert v[axis] == pytest.approx(-0.0125 * (4 - eta), rel=1e-6)


def test_tilted_pose_with_raw_sensor_bias_is_gravity_compensated():
    # rebias at home (the seed's procedure), then hold the tool at a 30-degree tilt: no hand, no motion
    cfg = Config()
    b = Bench(cfg, raw_bias=[1.5, -2.0, 3.0, 0.1, -0.05, 0.02])
    b.rebias()
    tilt = rotvec_to_matrix(np.array([0.0, math.radians(30), 0.0])) @ rotvec_to_matrix(b.pose[3:])
    from powersteer.core.frames import matrix_to_rotvec

    b.pose[3:] = matrix_to_rotvec(tilt)
    cmd = b.run(1.0)
    assert np.allclose(cmd.hand_wrench_base, 0.0, atol=1e-9)
    assert not cmd.twist_base.any()
    # without gravity compensation the tool's weight change reads as a hand force and moves the robot
    cfg2 = load_config(overrides=["gravity.model=none"])
    b2 = Bench(cfg2, raw_bias=[1.5, -2.0, 3.0, 0.1, -0.05, 0.02])
    b2.rebias()
    b2.pose[3:] = b.pose[3:]
    assert np.linalg.norm(b2.run(1.0).hand_wrench_base[:3]) > 1.0


def test_contact_compensation_removes_the_patient_reaction():
    # the hand presses down 10 N; the patient pushes back 10 N on the probe: the hand still means "down"
    b = Bench(Config())
    b.rebias()
    cmd = b.run(2.0, hand=(0, 0, -10.0), probe=(0, 0, 10.0))
    assert cmd.hand_wrench_base[2] == pytest.approx(-10.0, abs=1e-6)
    assert np.allclose(cmd.hand_wrench_base[3:], 0.0, atol=1e-6)
    # without compensation the wrist sees zero net force: the hand's push is lost (the seed's bounce)
    b2 = Bench(load_config(overrides=["contact.compensation=false"]))
    b2.rebias()
    cmd2 = b2.run(2.0, hand=(0, 0, -10.0), probe=(0, 0, 10.0))
    assert abs(cmd2.hand_wrench_base[2]) < 1e-6


def test_contact_fixture_blocks_lifting_while_in_contact():
    # a small upward pull while touching is held by the seed's half-space; sideways motion is free
    b = Bench(Config())
    b.rebias()
    cmd = b.run(2.0, hand=(3.0, 0, 1.5), probe=(0, 0, 5.0))
    assert cmd.fixture_active and Reason.FIXTURE in cmd.reasons
    assert cmd.twist_base[2] <= 1e-12
    assert cmd.twist_base[0] == pytest.approx(0.0125 * (3 - 0.95), rel=1e-6)


def test_a_deliberate_pull_lifts_the_probe_only_with_contact_compensation():
    pull = 6.0  # N upward, beyond fixture.pull_release_n (2 N)
    b = Bench(Config())
    b.rebias()
    cmd = b.run(2.0, hand=(0, 0, pull), probe=(0, 0, 5.0))
    assert cmd.fixture_active and Reason.FIXTURE not in cmd.reasons
    assert cmd.twist_base[2] == pytest.approx(0.0125 * (pull - 0.25), rel=1e-6)
    # without compensation the hand cannot be told from the patient's reaction: the seed's fixture holds
    b2 = Bench(load_config(overrides=["contact.compensation=false"]))
    b2.rebias()
    cmd2 = b2.run(2.0, hand=(0, 0, pull), probe=(0, 0, 5.0))
    assert cmd2.fixture_active and cmd2.twist_base[2] <= 1e-12


def test_filter_reduces_static_noise():
    b = Bench(Config())
    b.rebias()
    rng = np.random.default_rng(3)
    raw, filt = [], []
    for _ in range(3000):
        cmd = b.step(noise=rng)
        raw.append(b.ctl.last_hand_unfiltered_base[:3].copy())
        filt.append(cmd.hand_wrench_base[:3])
    raw, filt = np.array(raw[500:]), np.array(filt[500:])
    assert np.all(filt.std(axis=0) < 0.8 * raw.std(axis=0))


@pytest.mark.parametrize("fault", ["stale", "nan"])
def test_faults_zero_the_command_within_the_stop_cycles(fault):
    cfg = Config()
    b = Bench(cfg)
    b.rebias()
    cmd = b.run(1.0, hand=(10.0, 0, 0))
    assert cmd.twist_base[0] > 0.05
    n_stop = cfg.safety.fault_stop_cycles
    cycles = []
    detected = None
    for i in range(60):
        cmd = b.step(hand=(10.0, 0, 0), wrist=(fault != "stale"), nan=(fault == "nan"))
        cycles.append(np.abs(cmd.twist_base).max())
        want = Reason.WRIST_STALE if fault == "stale" else Reason.NAN_INPUT
        if detected is None and want in cmd.reasons:
            detected = i
    assert detected is not None
    if fault == "stale":   # 2.5 wrist periods + at most one sample interval
        assert detected * DT <= cfg.safety.wrist_stale_s + 0.01 + DT
    else:
        assert detected <= 5  # the next wrist sample (100 Hz) carries the NaN
    assert all(c == 0.0 for c in cycles[detected + n_stop - 1:])
    assert all(b2 <= a + 1e-15 for a, b2 in zip(cycles[detected:], cycles[detected + 1:], strict=False))
    assert not b.ctl.armed
    # healthy again: motion resumes only after re-arming
    cmd = b.run(0.2, hand=(10.0, 0, 0))
    assert not cmd.twist_base.any()
    assert b.ctl.arm()
    assert b.run(0.5, hand=(10.0, 0, 0)).twist_base[0] > 0.05


def test_same_inputs_same_outputs():
    out = []
    for _ in range(2):
        b = Bench(Config())
        b.rebias()
        rng = np.random.default_rng(7)
        out.append(np.array([b.step(hand=(4, 1, -2), noise=rng).twist_base for _ in range(500)]))
    assert np.array_equal(out[0], out[1])


@pytest.mark.parametrize(
    "kind", ["seed_kalman", "kalman", "kalman_steady", "butterworth", "one_euro", "butter_kalman", "scheduled", "none"]
)
@pytest.mark.parametrize("law", ["deadband", "sigmoid", "mass_damper"])
def test_every_filter_and_law_reaches_a_steady_push(kind, law):
    b = Bench(load_config(overrides=[f"filter.kind={kind}", f"law.kind={law}"]))
    b.rebias()
    v = b.run(1.5, hand=(6.0, 0, 0)).twist_base
    assert v[0] > 0.02 and np.allclose(v[1:], 0.0, atol=1e-6)
    if law == "deadband":
        assert v[0] == pytest.approx(0.0125 * (6 - 0.95), rel=1e-3)


def test_probe_noise_in_air_does_not_reach_the_hand_estimate():
    # hands off, in air: the probe reads only its noise (sigma 0.05 N/axis); the wrist reads nothing
    def hand_z_spread(overrides):
        b = Bench(load_config(overrides=overrides))
        b.rebias()
        rng = np.random.default_rng(5)
        zs = []
        for _ in range(3000):
            cmd = b.step(probe_noise=rng.normal(0, 0.05, 3))   # sampled at the probe's 50 Hz; not a force
            zs.append(b.ctl.last_hand_unfiltered_base[2])
        return np.std(zs[500:]), cmd

    gated, cmd = hand_z_spread([])
    ungated, _ = hand_z_spread(["contact.gate_low_n=0", "contact.gate_high_n=1e-9"])
    assert gated == 0.0 and not cmd.twist_base.any()
    assert ungated > 0.005      # the seed's eq. 12 applied in air adds the probe's (filtered) noise


def test_a_cancelled_rebias_keeps_the_old_offsets_and_a_later_one_completes():
    b = Bench(Config())
    b.rebias()
    w0, p0 = b.ctl.wrist_offset.copy(), b.ctl.probe_offset.copy()
    last = b.ctl.last_rebias
    b.raw_bias = b.raw_bias + np.array([2.0, 0, 0, 0, 0, 0])     # the sensor's zero slips by 2 N
    b.ctl.start_rebias(100)
    b.run(0.2)                                                   # 20 of the 100 wrist readings
    assert b.ctl.rebiasing and not b.ctl.arm()                   # no motion while averaging
    assert b.ctl.cancel_rebias() and not b.ctl.rebiasing
    assert not b.ctl.cancel_rebias()                             # nothing left to cancel
    np.testing.assert_array_equal(b.ctl.wrist_offset, w0)
    np.testing.assert_array_equal(b.ctl.probe_offset, p0)
    assert b.ctl.last_rebias is last and not b.ctl.armed
    b.rebias()                                                   # a complete one takes the slip
    np.testing.assert_allclose(b.ctl.wrist_offset - w0, [2.0, 0, 0, 0, 0, 0], atol=1e-9)


def test_a_load_cell_probe_is_rotated_by_its_own_mount():
    """frames.loadcell_zyx_rad (0, pi, 0): at home the cell's z axis points down, so a compression reading
    (0, 0, -F) is the patient's force +F along the base z axis; the Variense mount would turn it sideways."""
    from powersteer.core.frames import euler_zyx_to_matrix

    cfg = Config()
    R_home = rotvec_to_matrix(np.asarray(cfg.robot.home_tcp_pose[3:]))
    for sensor, key in (("loadcell", "loadcell_zyx_rad"), ("variense", "probe_zyx_rad")):
        ctl = Controller(cfg.controller_params(), probe_sensor=sensor)
        np.testing.assert_allclose(ctl.probe_mount.base_R_sensor(R_home),
                                   euler_zyx_to_matrix(*getattr(cfg.frames, key)), atol=1e-12)
    b = Bench(cfg)
    b.ctl = Controller(cfg.controller_params(), probe_sensor="loadcell")
    b.rebias()
    ps = ProbeSample(b.t, 10**6, np.array([0.0, 0.0, -8.0]))      # 8 N of compression along the cell's axis
    b.ctl.process_probe(ps, R_home)
    np.testing.assert_allclose(b.ctl.last_probe_unfiltered_base, [0.0, 0.0, 8.0], atol=1e-12)
    wrong = Controller(cfg.controller_params(), probe_sensor="variense")
    wrong.process_probe(ps, R_home)
    assert abs(wrong.last_probe_unfiltered_base[2]) < 1e-9        # the bug this guards: pushed sideways


def test_controller_takes_the_core_params_bundle():
    from powersteer.core.params import ControllerParams

    cfg = load_config(overrides=["law.kind=sigmoid", "probe_correction.online.hands_off=external",
                                 "probe_correction.linear.reference_hands_off_n=2.5", "control.rate_hz=125"])
    params = cfg.controller_params()
    assert isinstance(params, ControllerParams) and "twin" not in ControllerParams.model_fields
    assert params.law is cfg.law and params.safety is cfg.safety and params.robot is cfg.robot
    ctl = Controller(params)
    assert ctl.params is params and ctl.period_s == 1.0 / 125.0
    assert ctl._refit_external is True and ctl._refit_hands_off_n == 2.5
    assert type(ctl.law).__name__ == "SigmoidLaw"
    # the root is refused, with the fix named
    with pytest.raises(TypeError, match=r"cfg\.controller_params\(\)"):
        Controller(cfg)
