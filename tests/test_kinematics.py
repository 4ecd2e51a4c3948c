"""Forward kinematics on a 3-joint chain worked out by hand, and Jacobians against finite
differences."""

import numpy as np
import pytest

from solver.kinematics import ancestor_mask, forward_kinematics, point_jacobian, points_world
from solver.rotations import matrix_about_axis, matrix_from_rotvec, right_jacobian

# root -> a -> b. Offsets: a sits 1 m along the root's +X, b 2 m along a's +Y.
PARENTS = np.array([-1, 0, 1])
OFFSETS = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])


def test_three_joint_chain_by_hand():
    rot = np.stack([matrix_about_axis("Z", np.pi / 2),   # root: +90 deg about Z
                    matrix_about_axis("X", np.pi / 2),   # a: +90 deg about X
                    np.eye(3)])
    pos = OFFSETS.copy()
    pos[0] = [5.0, 0.0, 0.0]                              # root translated to x = 5
    rot_world, pos_world = forward_kinematics(PARENTS, rot, pos)
    # a = root + Rz90 (1,0,0) = (5,0,0) + (0,1,0)
    np.testing.assert_allclose(pos_world[1], [5.0, 1.0, 0.0], atol=1e-15)
    # b = a + Rz90 Rx90 (0,2,0): Rx90 (0,2,0) = (0,0,2); Rz90 (0,0,2) = (0,0,2)
    np.testing.assert_allclose(pos_world[2], [5.0, 1.0, 2.0], atol=1e-15)
    # A point 1 m along b's +X: Rz90 Rx90 (1,0,0) = Rz90 (1,0,0) = (0,1,0)
    tip = points_world(rot_world, pos_world, np.array([2]), np.array([[1.0, 0.0, 0.0]]))
    np.testing.assert_allclose(tip[0], [5.0, 2.0, 2.0], atol=1e-15)
    np.testing.assert_allclose(rot_world[2], rot[0] @ rot[1], atol=1e-15)


def test_fk_is_batched_over_frames():
    rng = np.random.default_rng(0)
    rot = matrix_from_rotvec(rng.normal(size=(4, 5, 3, 3)))
    pos = np.broadcast_to(OFFSETS, (4, 5, 3, 3)).copy()
    rot_world, pos_world = forward_kinematics(PARENTS, rot, pos)
    single = forward_kinematics(PARENTS, rot[2, 3], pos[2, 3])
    np.testing.assert_allclose(rot_world[2, 3], single[0], atol=1e-15)
    np.testing.assert_allclose(pos_world[2, 3], single[1], atol=1e-15)


def test_ancestor_mask():
    parents = np.array([-1, 0, 1, 0, 3])
    expected = np.array([[1, 0, 0, 0, 0],
                         [1, 1, 0, 0, 0],
                         [1, 1, 1, 0, 0],
                         [1, 0, 0, 1, 0],
                         [1, 0, 0, 1, 1]], dtype=bool)
    np.testing.assert_array_equal(ancestor_mask(parents), expected)


def test_point_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    parents = np.array([-1, 0, 1, 2, 1, 4])
    offsets = rng.normal(size=(6, 3))
    ref = matrix_from_rotvec(rng.normal(size=(6, 3)))
    w = rng.normal(size=(6, 3))
    joints = np.array([3, 5, 0, 2])
    local = rng.normal(size=(4, 3))

    def points_of(w):
        rw, pw = forward_kinematics(parents, ref @ matrix_from_rotvec(w), offsets)
        return points_world(rw, pw, joints, local)

    rw, pw = forward_kinematics(parents, ref @ matrix_from_rotvec(w), offsets)
    p = points_world(rw, pw, joints, local)
    jac = point_jacobian(rw, pw, ancestor_mask(parents), joints, p, right_jacobian(w))
    assert jac.shape == (4, 3, 6, 3)
    eps = 1e-6
    numeric = np.zeros_like(jac)
    for j in range(6):
        for b in range(3):
            dw = np.zeros_like(w)
            dw[j, b] = eps
            numeric[:, :, j, b] = (points_of(w + dw) - points_of(w - dw)) / (2 * eps)
    np.testing.assert_allclose(jac, numeric, atol=1e-7)
    # Joint 4 is not on joint 3's chain: exactly zero.
    np.testing.assert_array_equal(jac[0, :, 4, :], 0.0)


def test_chain_length_sums_the_offsets_below_the_first_joint():
    from solver.skeleton import Skeleton

    skel = Skeleton(("a", "b", "c", "d"), np.array([-1, 0, 1, 0]),
                    np.array([[0, 1, 0], [0, -3, 0], [0, 0, 4], [1, 0, 0]], float))
    assert skel.chain_length_m(["a", "b", "c"]) == 7.0
    with pytest.raises(ValueError, match="not a chain"):
        skel.chain_length_m(["a", "b", "d"])
