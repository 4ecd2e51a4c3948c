"""Rotation maths: inverses, derivatives by finite differences, and edge cases."""

import numpy as np
import pytest

from solver import rotations

RNG = np.random.default_rng(7)


def random_rotvecs(n, max_angle=3.0):
    axis = RNG.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis * RNG.uniform(0, max_angle, size=(n, 1))


def test_rotvec_matrix_round_trip_and_orthonormal():
    w = random_rotvecs(200)
    r = rotations.matrix_from_rotvec(w)
    np.testing.assert_allclose(r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    np.testing.assert_allclose(rotations.rotvec_from_matrix(r), w, atol=1e-9)


def test_small_angle_branch_is_continuous():
    w = np.array([[1e-9, -2e-9, 3e-9], [2e-6, 0, 0], [0.0, 0.0, 0.0]])
    r = rotations.matrix_from_rotvec(w)
    expected = np.eye(3) + rotations.skew(w)
    np.testing.assert_allclose(r, expected, atol=1e-11)


def test_batched_shapes():
    w = random_rotvecs(12).reshape(3, 4, 3)
    assert rotations.matrix_from_rotvec(w).shape == (3, 4, 3, 3)
    assert rotations.rotvec_from_matrix(rotations.matrix_from_rotvec(w)).shape == (3, 4, 3)
    assert rotations.euler_from_matrix(rotations.matrix_from_rotvec(w), "ZXY").shape == (3, 4, 3)


@pytest.mark.parametrize("order", ["ZYX", "ZXY", "XYZ", "YXZ"])
def test_euler_round_trip(order):
    r = rotations.matrix_from_rotvec(random_rotvecs(100))
    angles = rotations.euler_from_matrix(r, order)
    np.testing.assert_allclose(rotations.matrix_from_euler(angles, order), r, atol=1e-12)


def test_right_jacobian_by_finite_differences():
    w = random_rotvecs(20, max_angle=2.5)
    jr = rotations.right_jacobian(w)
    eps = 1e-6
    for k in range(3):
        dw = np.zeros(3)
        dw[k] = eps
        rel = np.swapaxes(rotations.matrix_from_rotvec(w), -1, -2) @ rotations.matrix_from_rotvec(
            w + dw)
        numeric = rotations.rotvec_from_matrix(rel) / eps
        np.testing.assert_allclose(numeric, jr[:, :, k], atol=1e-5)


def test_heading_tilt_split():
    r = rotations.matrix_from_rotvec(random_rotvecs(100, max_angle=2.0))
    heading, tilt = rotations.heading_tilt_from_matrix(r)
    np.testing.assert_array_equal(tilt[:, 1], 0.0)
    np.testing.assert_allclose(rotations.yaw_matrix(heading) @ rotations.matrix_from_rotvec(tilt),
                               r, atol=1e-12)
    # A pure yaw has no tilt, whatever its angle.
    h, t = rotations.heading_tilt_from_matrix(rotations.yaw_matrix(np.array([0.3, -2.9, 3.1])))
    np.testing.assert_allclose(h, [0.3, -2.9, 3.1], atol=1e-12)
    np.testing.assert_allclose(t, 0.0, atol=1e-12)


def test_geodesic_angle_and_slerp():
    a = rotations.matrix_from_rotvec(random_rotvecs(50))
    delta = random_rotvecs(50, max_angle=3.1)
    b = a @ rotations.matrix_from_rotvec(delta)
    np.testing.assert_allclose(rotations.geodesic_angle(a, b), np.linalg.norm(delta, axis=1),
                               atol=1e-9)
    half = rotations.slerp(a, b, np.full(50, 0.5))
    np.testing.assert_allclose(rotations.geodesic_angle(a, half),
                               0.5 * np.linalg.norm(delta, axis=1), atol=1e-9)
    np.testing.assert_allclose(rotations.geodesic_angle(a, a), 0.0, atol=1e-15)
    np.testing.assert_allclose(rotations.geodesic_angle(np.eye(3), np.diag([1e0, 1, 1]) @
                               rotations.matrix_about_axis("X", 1e-7)), 1e-7, rtol=1e-6)


def test_chordal_mean_of_symmetric_set_is_centre():
    centre = rotations.matrix_from_rotvec(np.array([0.4, -0.2, 0.9]))
    d = random_rotvecs(10, max_angle=0.5)
    ms = np.concatenate([centre @ rotations.matrix_from_rotvec(d),
                         centre @ rotations.matrix_from_rotvec(-d)])
    np.testing.assert_allclose(rotations.chordal_mean(ms), centre, atol=1e-12)


def test_continuous_rotvecs_run_through_pi():
    # A joint turning steadily about X from 0 to 1.8 pi: principal rotation vectors flip
    # sign at pi; the continuous ones keep growing.
    angles = np.linspace(0.0, 1.8 * np.pi, 50)
    axis = np.array([0.6, 0.0, 0.8])
    mats = rotations.matrix_from_rotvec(angles[:, None] * axis)
    w = rotations.continuous_rotvecs(mats[:, None])[:, 0]
    np.testing.assert_allclose(w, angles[:, None] * axis, atol=1e-9)
    np.testing.assert_allclose(rotations.matrix_from_rotvec(w), mats, atol=1e-12)
    principal = rotations.rotvec_from_matrix(mats)
    assert np.max(np.abs(np.diff(principal, axis=0))) > 3.0


def test_continuous_rotvecs_are_principal_when_small():
    w = random_rotvecs(30, max_angle=0.5).reshape(10, 3, 3)
    mats = rotations.matrix_from_rotvec(w)
    np.testing.assert_allclose(rotations.continuous_rotvecs(mats)[0], w[0], atol=1e-12)


def test_continuous_rotvecs_restart_after_a_jump():
    # Smoothly past pi, then a glitch of ~pi in one frame: afterwards principal again.
    angles = np.concatenate([np.linspace(2.5, 3.6, 12), [0.3, 0.35]])
    axis = np.array([0.0, 0.0, 1.0])
    mats = rotations.matrix_from_rotvec(angles[:, None] * axis)
    w = rotations.continuous_rotvecs(mats)
    np.testing.assert_allclose(w[:12], angles[:12, None] * axis, atol=1e-9)
    np.testing.assert_allclose(w[12:], angles[12:, None] * axis, atol=1e-9)


def test_inverse_right_jacobian():
    w = random_rotvecs(30, max_angle=2.8)
    np.testing.assert_allclose(rotations.inverse_right_jacobian(w) @ rotations.right_jacobian(w),
                               np.broadcast_to(np.eye(3), (30, 3, 3)), atol=1e-9)
    tiny = np.array([[1e-6, 0.0, 2e-6]])
    np.testing.assert_allclose(rotations.inverse_right_jacobian(tiny)
                               @ rotations.right_jacobian(tiny), np.eye(3)[None], atol=1e-12)
