"""Gravity compensation and identification (SPEC §3.3): both models against independently generated data."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from powersteer.config import Config
from powersteer.core import gravity as gr
from powersteer.core.frames import PRESETS, rot_x, rot_y, rot_z
from powersteer.core.params import GravityParams

G = 9.81
R_HOME = PRESETS["robotiq"]  # base_R_sensor at home (SPEC §3.2)


# ---------------------------------------------------------------- independent data generation
def load(R: np.ndarray, m: float, c: np.ndarray, g: float = G) -> np.ndarray:
    """The tool's gravity wrench in the sensor frame, written out from the physics (no model code)."""
    g_s = R.T @ np.array([0.0, 0.0, -g])
    f = m * g_s
    return np.concatenate([f, np.cross(c, f)])


def tilted_poses(n: int, max_tilt_rad: float, seed: int) -> list[np.ndarray]:
    """Orientations of the sensor tilted from home about random axes, plus random spin about vertical."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        axis = rng.normal(size=3)
        axis[2] = 0.0
        axis /= np.linalg.norm(axis)
        tilt = Rotation.from_rotvec(axis * rng.uniform(0.0, max_tilt_rad)).as_matrix()
        out.append(tilt @ rot_z(rng.uniform(-math.pi, math.pi)) @ R_HOME)
    return out


M_TRUE = 0.48
C_TRUE = np.array([-0.0125, -0.00033, 0.045])
FB_TRUE = np.array([2.1, -1.4, 3.7])
TB_TRUE = np.array([0.11, -0.06, 0.025])
THETA_TRUE = np.concatenate([[M_TRUE], M_TRUE * C_TRUE, FB_TRUE, TB_TRUE])


# ---------------------------------------------------------------- noiseless recovery
def test_ten_param_recovers_true_parameters_noiseless() -> None:
    Rs = [Rotation.random(random_state=i).as_matrix() for i in range(12)]
    samples = [(R, load(R, M_TRUE, C_TRUE) + np.concatenate([FB_TRUE, TB_TRUE])) for R in Rs]
    res = gr.identify_ten_param(samples, g=G)
    np.testing.assert_allclose(res.parameters, THETA_TRUE, atol=1e-9, rtol=0)
    assert res.mass_kg == pytest.approx(M_TRUE, abs=1e-9)
    np.testing.assert_allclose(res.com_m, C_TRUE, atol=1e-9)
    np.testing.assert_allclose(res.force_bias_n, FB_TRUE, atol=1e-9)
    np.testing.assert_allclose(res.torque_bias_nm, TB_TRUE, atol=1e-9)
    assert res.rms_force_n < 1e-12 and res.rms_torque_nm < 1e-12
    assert res.residuals.shape == (12, 6)
    assert 1.0 <= res.condition_number < 3.0  # random over the sphere: near-ideal design


def test_ten_param_on_a_sensor_zeroed_at_home() -> None:
    # zeroing only moves the biases: f_bias = -w_grav(home) exactly
    Rs = tilted_poses(12, math.radians(50), seed=11)
    w_home = load(R_HOME, M_TRUE, C_TRUE)
    samples = [(R, load(R, M_TRUE, C_TRUE) - w_home) for R in Rs]
    res = gr.identify_ten_param(samples, g=G)
    assert res.mass_kg == pytest.approx(M_TRUE, abs=1e-9)
    np.testing.assert_allclose(res.com_m, C_TRUE, atol=1e-9)
    np.testing.assert_allclose(np.concatenate([res.force_bias_n, res.torque_bias_nm]), -w_home, atol=1e-9)


def test_seed_model_recovers_weight_and_com_noiseless() -> None:
    c = np.array([-0.0125, -0.00033, 0.0])  # seed: c_z = 0
    Rs = tilted_poses(12, math.radians(45), seed=12)
    w_home = load(R_HOME, M_TRUE, c)
    samples = [(R, load(R, M_TRUE, c) - w_home) for R in Rs]  # zeroed at home (SPEC §3.1)
    res = gr.identify_seed(samples, R_HOME, g=G)
    assert res.parameters[0] == pytest.approx(M_TRUE * G, abs=1e-9)  # weight W = m g
    np.testing.assert_allclose(res.parameters[1:], c[:2], atol=1e-9, rtol=0)
    assert res.mass_kg == pytest.approx(M_TRUE, abs=1e-9)
    assert res.rms_force_n < 1e-12 and res.rms_torque_nm < 1e-12
    assert res.parameter_names == ("weight", "c_x", "c_y")


# ---------------------------------------------------------------- noise
SIG_F, SIG_T, K_POSES, N_PER_POSE = 0.3, 0.03, 32, 1000


def noisy_samples(rng: np.random.Generator, Rs: list[np.ndarray]) -> list[tuple]:
    out = []
    for R in Rs:
        truth = load(R, M_TRUE, C_TRUE) + np.concatenate([FB_TRUE, TB_TRUE])
        noise = rng.normal(size=(N_PER_POSE, 6)) * np.array([SIG_F] * 3 + [SIG_T] * 3)
        out.append((R, (truth + noise).mean(axis=0), N_PER_POSE))
    return out


def test_ten_param_noisy_accuracy_and_standard_errors() -> None:
    Rs = tilted_poses(K_POSES, math.radians(60), seed=21)
    rng = np.random.default_rng(2024)
    res = gr.identify_ten_param(noisy_samples(rng, Rs), g=G)
    mass_err = abs(res.mass_kg - M_TRUE) / M_TRUE
    com_err = float(np.linalg.norm(res.com_m - C_TRUE))
    print(f"\nnoisy 10-param: mass error {mass_err * 100:.4f} %, CoM error {com_err * 1e3:.4f} mm, "
          f"SE m {res.mass_se_kg:.2e} kg, SE c {res.com_se_m * 1e3} mm, cond {res.condition_number:.2f}")
    assert mass_err < 0.01
    assert com_err < 0.002
    # the residual-based noise estimate recovers the per-sample sigma (pose means of 1000 samples)
    assert res.sigma_force_n == pytest.approx(SIG_F, rel=0.2)
    assert res.sigma_torque_nm == pytest.approx(SIG_T, rel=0.2)
    assert res.rms_force_n == pytest.approx(SIG_F / math.sqrt(N_PER_POSE), rel=0.3)

    # standard errors consistent with the actual errors over repetitions (same poses, new noise)
    z = []
    zc = []
    for _ in range(50):
        r = gr.identify_ten_param(noisy_samples(rng, Rs), g=G)
        z.append((r.parameters - THETA_TRUE) / r.standard_errors)
        zc.append((r.com_m - C_TRUE) / r.com_se_m)
    z = np.array(z)
    zc = np.array(zc)
    per_param = z.std(axis=0)
    print("error/SE std per parameter:", np.round(per_param, 2), "CoM:", np.round(zc.std(axis=0), 2))
    # 50 draws: the std of a unit-variance sample std is ~0.1; bands are ~4 of those
    assert np.all((per_param > 0.6) & (per_param < 1.45)), per_param
    assert 0.85 < z.std() < 1.15
    assert np.all((zc.std(axis=0) > 0.6) & (zc.std(axis=0) < 1.45))
    assert np.all(np.abs(z.mean(axis=0)) < 0.6)  # unbiased


def test_seed_model_noisy_standard_errors_and_counts_weighting() -> None:
    c = np.array([-0.0125, -0.00033, 0.0])
    Rs = tilted_poses(K_POSES, math.radians(45), seed=31)
    rng = np.random.default_rng(7)
    w_home = load(R_HOME, M_TRUE, c)
    z = []
    for _ in range(50):
        samples = []
        for R in Rs:
            noise = rng.normal(size=(N_PER_POSE, 6)) * np.array([SIG_F] * 3 + [SIG_T] * 3)
            samples.append((R, load(R, M_TRUE, c) - w_home + noise.mean(axis=0)))
        r = gr.identify_seed(samples, R_HOME, g=G, counts=[N_PER_POSE] * K_POSES)
        z.append((r.parameters - [M_TRUE * G, c[0], c[1]]) / r.standard_errors)
    z = np.array(z)
    assert abs(r.mass_kg - M_TRUE) / M_TRUE < 0.01
    assert np.all((z.std(axis=0) > 0.6) & (z.std(axis=0) < 1.45)), z.std(axis=0)


def test_counts_weight_the_poses() -> None:
    # one pose averaged 100x longer than the others pulls the fit toward itself: a disturbed pose
    # with a large count must dominate its own residual less than with equal counts
    Rs = tilted_poses(6, math.radians(50), seed=41)
    samples = [(R, load(R, M_TRUE, C_TRUE)) for R in Rs]
    bumped = [(R, w + (np.array([0.5, 0, 0, 0, 0, 0]) if i == 0 else 0)) for i, (R, w) in enumerate(samples)]
    eq = gr.identify_ten_param(bumped, g=G)
    heavy = gr.identify_ten_param(bumped, g=G, counts=[100, 1, 1, 1, 1, 1])
    assert abs(heavy.residuals[0, 0]) < 0.2 * abs(eq.residuals[0, 0])
    with pytest.raises(ValueError, match="one count per pose"):
        gr.identify_ten_param(samples, g=G, counts=[1, 2])
    with pytest.raises(ValueError, match="whole numbers >= 1"):
        gr.identify_ten_param(samples, g=G, counts=[0, 1, 1, 1, 1, 1])


# ---------------------------------------------------------------- degenerate pose sets
def _spin_only(n: int) -> list[np.ndarray]:
    """Rotations about the base vertical only: gravity in the sensor frame never changes."""
    return [rot_z(a) @ R_HOME for a in np.linspace(0, 2 * math.pi, n, endpoint=False)]


def test_parallel_gravity_directions_raise_before_solving(monkeypatch: pytest.MonkeyPatch) -> None:
    Rs = _spin_only(12)
    samples = [(R, load(R, M_TRUE, C_TRUE)) for R in Rs]

    def no_solve(*a, **k):  # the check must come first
        raise AssertionError("lstsq called on a degenerate pose set")

    monkeypatch.setattr(gr.np.linalg, "lstsq", no_solve)
    with pytest.raises(gr.GravityIdentificationError, match="12 poses span only one gravity direction") as e:
        gr.identify_ten_param(samples, g=G)
    assert "add poses tilted about at least two different axes" in str(e.value)
    assert isinstance(e.value, ValueError)
    cond, spread = gr.check_pose_set(Rs)
    assert math.isinf(cond) and not spread.ok and "one gravity direction" in spread.problem
    with pytest.raises(gr.GravityIdentificationError, match="gravity direction of the home pose"):
        gr.identify_seed(samples, R_HOME, g=G)


def test_too_few_poses_and_two_directions_raise() -> None:
    Rs = tilted_poses(2, math.radians(40), seed=51)
    samples = [(R, load(R, M_TRUE, C_TRUE)) for R in Rs]
    with pytest.raises(gr.GravityIdentificationError, match="only 2 poses.*at least 3"):
        gr.identify_ten_param(samples, g=G)
    with pytest.raises(gr.GravityIdentificationError, match="only 2 poses"):
        gr.identify_seed(samples, R_HOME, g=G)
    with pytest.raises(gr.GravityIdentificationError, match="no poses|only 0 poses"):
        gr.identify_ten_param([], g=G)
    # 8 poses but only two distinct gravity directions: c along their difference is unobservable
    two = [Rs[i % 2] for i in range(8)]
    with pytest.raises(gr.GravityIdentificationError, match="only two gravity directions"):
        gr.identify_ten_param([(R, load(R, M_TRUE, C_TRUE)) for R in two], g=G)


def test_small_tilts_about_one_axis_are_ill_conditioned() -> None:
    Rs = [R_HOME @ rot_x(a) for a in np.linspace(-math.radians(2), math.radians(2), 12)]
    cond, spread = gr.check_pose_set(Rs)
    assert cond > 100 and "condition number" in spread.problem and "tilt the tool further" in spread.problem
    with pytest.raises(gr.GravityIdentificationError, match="condition number"):
        gr.identify_ten_param([(R, load(R, M_TRUE, C_TRUE)) for R in Rs], g=G)
    # the same check accepts a spread set, and its limit comes from the config
    good = [R_HOME] + [R_HOME @ rot_x(s * 0.5) for s in (-1, 1)] + [R_HOME @ rot_y(s * 0.5) for s in (-1, 1)]
    cond_good, spread_good = gr.check_pose_set(good)
    assert spread_good.ok and cond_good < 10
    assert gr.check_pose_set(good, max_condition_number=1.5).spread.problem is not None
    cfg = GravityParams(max_condition_number=cond_good * 0.9)
    with pytest.raises(gr.GravityIdentificationError, match="exceeds the limit"):
        gr.identify([(R, load(R, M_TRUE, C_TRUE)) for R in good], cfg)


# ---------------------------------------------------------------- compensation
@pytest.mark.parametrize("kind", ["seed", "ten_param"])
def test_compensate_removes_exact_gravity_and_returns_hand_wrench(kind: str) -> None:
    rng = np.random.default_rng(61)
    if kind == "seed":
        c = np.array([-0.0125, -0.00033, 0.0])
        Rs_id = tilted_poses(12, math.radians(45), seed=62)
        w_home = load(R_HOME, M_TRUE, c)
        res = gr.identify_seed([(R, load(R, M_TRUE, c) - w_home) for R in Rs_id], R_HOME, g=G)

        def reading(R):
            return load(R, M_TRUE, c) - w_home
    else:
        c = C_TRUE
        b = np.concatenate([FB_TRUE, TB_TRUE])
        Rs_id = [Rotation.random(random_state=100 + i).as_matrix() for i in range(12)]
        res = gr.identify_ten_param([(R, load(R, M_TRUE, c) + b) for R in Rs_id], g=G)

        def reading(R):
            return load(R, M_TRUE, c) + b
    model = res.to_model()
    assert model.kind == kind
    for R in Rotation.random(50, random_state=63).as_matrix():
        w = reading(R)
        np.testing.assert_allclose(model.compensate(w, R), 0.0, atol=1e-12)
        np.testing.assert_allclose(model.expected_wrench(R), w, atol=1e-12)
        hand = rng.normal(size=6) * [5, 5, 5, 0.5, 0.5, 0.5]
        np.testing.assert_allclose(model.compensate(w + hand, R), hand, atol=1e-12)


def test_seed_model_is_eq5() -> None:
    c = np.array([-0.0125, -0.00033, 0.0])
    model = gr.SeedGravityModel(M_TRUE * G, c[:2], R_HOME, G)
    for R in Rotation.random(20, random_state=71).as_matrix():
        w_ext = np.arange(6.0)
        eq5 = w_ext - load(R, M_TRUE, c) + load(R_HOME, M_TRUE, c)
        np.testing.assert_allclose(model.compensate(w_ext, R), eq5, atol=1e-13)
        np.testing.assert_allclose(model.gravity_wrench(R), load(R, M_TRUE, c), atol=1e-13)
    np.testing.assert_allclose(model.expected_wrench(R_HOME), 0.0, atol=0)  # zeroed at home, exactly
    assert model.mass_kg == pytest.approx(M_TRUE)


def test_from_config_models_agree_and_round_trip() -> None:
    cfg = Config().gravity  # ten_param, zeroed at home, seed's numbers
    ten = gr.from_config(cfg, R_HOME)
    seed = gr.from_config(cfg.model_copy(update={"model": "seed"}), R_HOME)
    none = gr.from_config(cfg.model_copy(update={"model": "none"}), R_HOME)
    assert isinstance(ten, gr.TenParamGravityModel) and isinstance(seed, gr.SeedGravityModel)
    for R in Rotation.random(20, random_state=81).as_matrix():
        w = np.linspace(-1, 1, 6)
        np.testing.assert_allclose(ten.compensate(w, R), seed.compensate(w, R), atol=1e-12)
        np.testing.assert_allclose(none.compensate(w, R), w, atol=0)
    np.testing.assert_allclose(ten.compensate(np.zeros(6), R_HOME), 0.0, atol=1e-15)
    # identified values -> config -> the same model, for a zeroed and for an un-zeroed sensor
    Rs = [Rotation.random(random_state=200 + i).as_matrix() for i in range(12)]
    b = np.concatenate([FB_TRUE, TB_TRUE])
    res = gr.identify_ten_param([(R, load(R, M_TRUE, C_TRUE) + b) for R in Rs], g=G)
    for zeroed in (True, False):
        vals = res.config_values(zeroed_at_home=zeroed, base_R_sensor_home=R_HOME)
        rebuilt = gr.from_config(GravityParams(**vals), R_HOME)
        for R in Rs:
            expected = res.to_model().expected_wrench(R)
            np.testing.assert_allclose(rebuilt.expected_wrench(R), expected, atol=1e-12)


def test_model_input_errors() -> None:
    with pytest.raises(ValueError, match="com_m"):
        gr.TenParamGravityModel(0.5, [0.0, 0.0])
    with pytest.raises(ValueError, match="weight_n"):
        gr.SeedGravityModel(-1.0, [0, 0], R_HOME)
    with pytest.raises(ValueError, match="not orthonormal"):
        gr.SeedGravityModel(1.0, [0, 0], 2 * np.eye(3))
    with pytest.raises(ValueError, match="wrench_sensor must be 6 finite"):
        gr.identify_ten_param([(np.eye(3), [0, 0, 0])] * 3)
    with pytest.raises(ValueError, match="expected \\(base_R_sensor"):
        gr.identify_ten_param([(np.eye(3),)] * 3)
    with pytest.raises(ValueError, match="nothing to identify"):
        gr.identify([], GravityParams(model="none"))


def test_compensate_is_the_reading_less_the_hand_free_reading() -> None:
    """The hot-path form (no validation; its cost is in benchmarks/hot_path.py) equals the definition."""
    model = gr.from_config(Config().gravity, R_HOME)
    R = Rotation.random(random_state=1).as_matrix()
    w = np.linspace(-3, 3, 6)
    np.testing.assert_allclose(model.compensate(w, R), w - model.expected_wrench(R), atol=1e-15)
    np.testing.assert_allclose(model.compensate(model.expected_wrench(R_HOME), R_HOME), np.zeros(6), atol=1e-12)
