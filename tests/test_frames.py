"""Frames: SPEC §3.2 presets, rotation vectors against scipy, wrench transforms, sensor mounting."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from powersteer.config import Config
from powersteer.core import frames as fr

SPEC_MATRICES = {
    "robotiq": [[0, 1, 0], [-1, 0, 0], [0, 0, 1]],
    "variense": [[0, -1, 0], [0, 0, -1], [1, 0, 0]],
    "honeywell": [[-1, 0, 0], [0, 1, 0], [0, 0, -1]],
}


def _random_rotations(n: int, seed: int) -> np.ndarray:
    return Rotation.random(n, random_state=seed).as_matrix()


@pytest.mark.parametrize("name", sorted(SPEC_MATRICES))
def test_presets_reproduce_spec_matrices(name: str) -> None:
    np.testing.assert_allclose(fr.PRESETS[name], SPEC_MATRICES[name], atol=1e-12, rtol=0)
    z, y, x = fr.PRESET_EULER_ZYX[name]
    np.testing.assert_allclose(fr.euler_zyx_to_matrix(z, y, x), SPEC_MATRICES[name], atol=1e-12, rtol=0)


def test_config_defaults_are_the_presets() -> None:
    cfg = Config().frames
    pairs = (("wrist_zyx_rad", "robotiq"), ("probe_zyx_rad", "variense"), ("loadcell_zyx_rad", "honeywell"))
    for key, name in pairs:
        R = fr.euler_zyx_to_matrix(*getattr(cfg, key))
        np.testing.assert_allclose(R, SPEC_MATRICES[name], atol=1e-12)


def test_euler_zyx_matches_scipy_intrinsic_and_elementary_product() -> None:
    rng = np.random.default_rng(1)
    for z, y, x in rng.uniform(-math.pi, math.pi, (200, 3)):
        R = fr.euler_zyx_to_matrix(z, y, x)
        np.testing.assert_allclose(R, Rotation.from_euler("ZYX", [z, y, x]).as_matrix(), atol=1e-12, rtol=0)
        np.testing.assert_allclose(R, fr.rot_z(z) @ fr.rot_y(y) @ fr.rot_x(x), atol=1e-12, rtol=0)
        z2, y2, x2 = fr.matrix_to_euler_zyx(R)
        assert abs(y2) <= math.pi / 2 + 1e-15
        np.testing.assert_allclose(fr.euler_zyx_to_matrix(z2, y2, x2), R, atol=1e-12, rtol=0)
        ref = Rotation.from_matrix(R).as_euler("ZYX")
        np.testing.assert_allclose((z2, y2, x2), ref, atol=1e-9)


def test_euler_inverse_at_gimbal_lock_round_trips_the_matrix() -> None:
    R = fr.PRESETS["variense"]  # y = -pi/2
    z, y, x = fr.matrix_to_euler_zyx(R)
    assert y == pytest.approx(-math.pi / 2, abs=1e-12)
    np.testing.assert_allclose(fr.euler_zyx_to_matrix(z, y, x), R, atol=1e-12)
    R2 = fr.euler_zyx_to_matrix(0.3, math.pi / 2, 0.5)
    np.testing.assert_allclose(fr.euler_zyx_to_matrix(*fr.matrix_to_euler_zyx(R2)), R2, atol=1e-12)


def _rotvecs_near(angle: float, n: int, seed: int) -> np.ndarray:
    axes = np.random.default_rng(seed).normal(size=(n, 3))
    return axes / np.linalg.norm(axes, axis=1, keepdims=True) * angle


@pytest.mark.parametrize(
    "angle", [0.0, 1e-14, 1e-9, 1e-7, 9.9e-7, 1.01e-6, 1e-4, 0.3, 1.0, 2.5, math.pi - 1e-4,
              math.pi - 1e-7, math.pi - 1e-10]
)
def test_rotvec_to_matrix_and_back_match_scipy(angle: float) -> None:
    for r in _rotvecs_near(angle, 20, seed=int(angle * 1e6) % 1000):
        R = fr.rotvec_to_matrix(r)
        R_ref = Rotation.from_rotvec(r).as_matrix()
        np.testing.assert_allclose(R, R_ref, atol=1e-12, rtol=0)
        r_back = fr.matrix_to_rotvec(R_ref)
        np.testing.assert_allclose(r_back, Rotation.from_matrix(R_ref).as_rotvec(), atol=1e-12, rtol=0)
        np.testing.assert_allclose(r_back, r, atol=1e-9, rtol=0)  # the input itself (angle < pi)


def test_rotvec_random_rotations_match_scipy() -> None:
    for R in _random_rotations(500, seed=2):
        r = fr.matrix_to_rotvec(R)
        np.testing.assert_allclose(r, Rotation.from_matrix(R).as_rotvec(), atol=1e-12, rtol=0)
        np.testing.assert_allclose(fr.rotvec_to_matrix(r), R, atol=1e-12, rtol=0)


def test_rotvec_exactly_pi_is_one_of_the_two_valid_answers() -> None:
    for axis in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -2, 3], [-1, 0.5, 0.1]):
        a = np.asarray(axis, float) / np.linalg.norm(axis)
        R = Rotation.from_rotvec(math.pi * a).as_matrix()
        r = fr.matrix_to_rotvec(R)
        assert np.linalg.norm(r) == pytest.approx(math.pi, abs=1e-12)
        assert min(np.abs(r - math.pi * a).max(), np.abs(r + math.pi * a).max()) < 1e-12
        np.testing.assert_allclose(fr.rotvec_to_matrix(r), R, atol=1e-12)


def test_rotvec_beyond_pi_and_home_pose() -> None:
    r = np.array([0.0, 0.0, 4.0])  # UR can report angles > pi; same rotation as 4 - 2pi
    np.testing.assert_allclose(fr.rotvec_to_matrix(r), fr.rot_z(4.0), atol=1e-12)
    R_home, p = fr.pose_to_matrix(Config().robot.home_tcp_pose)
    np.testing.assert_allclose(R_home, np.diag([1.0, -1.0, -1.0]), atol=1e-12)  # tool z points down
    np.testing.assert_allclose(p, [0.1, -0.45, 0.35])
    np.testing.assert_allclose(fr.matrix_to_pose(R_home, p), [0.1, -0.45, 0.35, math.pi, 0, 0], atol=1e-12)


def test_rotate_and_transport_wrench_physics() -> None:
    rng = np.random.default_rng(3)
    for b_R_a in _random_rotations(50, seed=4):
        f_a = rng.normal(size=3)
        q_a = rng.normal(size=3)          # point of application in frame a
        tau0_a = rng.normal(size=3)       # plus a pure couple
        w_a = np.concatenate([f_a, np.cross(q_a, f_a) + tau0_a])
        b_p_a = rng.normal(size=3)
        w_rot = fr.rotate_wrench(b_R_a, w_a)
        np.testing.assert_allclose(w_rot, np.concatenate([b_R_a @ w_a[:3], b_R_a @ w_a[3:]]), atol=1e-14)
        w_b = fr.transport_wrench(b_R_a, b_p_a, w_a)
        # independent: the force acts at b_p_a + R q_a (in b); the couple just rotates
        q_b = b_p_a + b_R_a @ q_a
        f_b = b_R_a @ f_a
        expected = np.concatenate([f_b, np.cross(q_b, f_b) + b_R_a @ tau0_a])
        np.testing.assert_allclose(w_b, expected, atol=1e-13)
        # power is frame invariant: wrench · twist of a rigid body
        v_b, om_b = rng.normal(size=3), rng.normal(size=3)   # twist at b's origin, in b
        v_a = b_R_a.T @ (v_b + np.cross(om_b, b_p_a))          # velocity of a's origin, in a
        om_a = b_R_a.T @ om_b
        power_a = w_a @ np.concatenate([v_a, om_a])
        assert w_b @ np.concatenate([v_b, om_b]) == pytest.approx(power_a, abs=1e-12)


def test_transport_composes() -> None:
    rng = np.random.default_rng(5)
    R1, R2 = _random_rotations(2, seed=6)
    p1, p2, w = rng.normal(size=3), rng.normal(size=3), rng.normal(size=6)
    # a -> b (R1, p1), b -> c (R2, p2) equals a -> c (R2 R1, p2 + R2 p1)
    two_step = fr.transport_wrench(R2, p2, fr.transport_wrench(R1, p1, w))
    np.testing.assert_allclose(two_step, fr.transport_wrench(R2 @ R1, p2 + R2 @ p1, w), atol=1e-13)


def test_tcp_R_sensor_from_home_carries_the_sensor_with_the_tool() -> None:
    home_R_tcp, _ = fr.pose_to_matrix(Config().robot.home_tcp_pose)
    Rs_home = fr.PRESETS["robotiq"]
    tcp_R_s = fr.tcp_R_sensor_from_home(Rs_home, home_R_tcp)
    np.testing.assert_allclose(home_R_tcp @ tcp_R_s, Rs_home, atol=1e-15)
    # rotate the tool by 0.7 rad about the base z axis: the sensor turns with it
    base_R_tcp = fr.rot_z(0.7) @ home_R_tcp
    np.testing.assert_allclose(base_R_tcp @ tcp_R_s, fr.rot_z(0.7) @ Rs_home, atol=1e-15)
    # tilt about the tool's own x axis: the sensor turns about the same physical axis
    base_R_tcp = home_R_tcp @ fr.rot_x(0.4)
    axis_base = home_R_tcp[:, 0]
    expected = Rotation.from_rotvec(0.4 * axis_base).as_matrix() @ Rs_home
    np.testing.assert_allclose(base_R_tcp @ tcp_R_s, expected, atol=1e-12)


def test_sensor_mount_from_config_kinematic_and_fixed() -> None:
    cfg = Config()
    mount = fr.SensorMount.from_config(cfg.frames, "wrist", cfg.robot.home_tcp_pose)
    home_R_tcp, _ = fr.pose_to_matrix(cfg.robot.home_tcp_pose)
    np.testing.assert_allclose(mount.base_R_sensor(home_R_tcp), SPEC_MATRICES["robotiq"], atol=1e-12)
    moved = fr.rot_y(0.5) @ home_R_tcp
    np.testing.assert_allclose(mount.base_R_sensor(moved), fr.rot_y(0.5) @ fr.PRESETS["robotiq"], atol=1e-12)
    cfg.frames.mode = "fixed"
    fixed = fr.SensorMount.from_config(cfg.frames, "probe", cfg.robot.home_tcp_pose)
    np.testing.assert_allclose(fixed.base_R_sensor(moved), SPEC_MATRICES["variense"], atol=1e-12)
    with pytest.raises(ValueError, match="sensor 'hand' must be one of"):
        fr.SensorMount.from_config(cfg.frames, "hand", cfg.robot.home_tcp_pose)  # type: ignore[arg-type]


def test_bad_inputs_raise_clear_errors() -> None:
    with pytest.raises(ValueError, match="not orthonormal"):
        fr.matrix_to_rotvec(2 * np.eye(3))
    with pytest.raises(ValueError, match="reflection"):
        fr.matrix_to_rotvec(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="3x3"):
        fr.tcp_R_sensor_from_home(np.eye(2), np.eye(3))
    with pytest.raises(ValueError, match="NaN"):
        fr.check_rotation(np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="6 numbers"):
        fr.pose_to_matrix([0, 0, 0])
    with pytest.raises(ValueError, match="6 components"):
        fr.rotate_wrench(np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="not finite"):
        fr.euler_zyx_to_matrix(0.0, math.nan, 0.0)


