"""The compiled loops (`solver.kernels`) against independent references: scipy's rotations
and densities, and forward kinematics written as a plain recursion over the tree."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import multivariate_normal

from solver.conventions import UP_AXIS_INDEX
from solver.kernels import gaussian_log_density_3d, joint_chain, posed_rotations, rodrigues
from solver.kinematics import forward_kinematics
from solver.pose import TILT_AXES

RNG = np.random.default_rng(7)
#: A 7-joint tree with two branches (each parent before its children).
PARENTS = np.array([-1, 0, 1, 2, 0, 4, 1])


def test_rodrigues_is_scipys_rotation_at_every_angle():
    angles = np.concatenate([[0.0, 1e-9, 1e-7, 1e-6, 2e-6, 0.3, 2.0, np.pi - 1e-9, np.pi],
                             RNG.uniform(0, np.pi, 50)])
    axes = RNG.normal(size=(len(angles), 3))
    rotvec = axes / np.linalg.norm(axes, axis=1, keepdims=True) * angles[:, None]
    np.testing.assert_allclose(rodrigues(rotvec), Rotation.from_rotvec(rotvec).as_matrix(),
                               atol=1e-14)


def _reference_chain(parents, rot_local, pos_local):
    rot_w, pos_w = np.empty_like(rot_local), np.empty_like(pos_local)
    for j, p in enumerate(parents):
        if p < 0:
            rot_w[:, j], pos_w[:, j] = rot_local[:, j], pos_local[:, j]
        else:
            rot_w[:, j] = rot_w[:, p] @ rot_local[:, j]
            pos_w[:, j] = pos_w[:, p] + np.einsum("fab,fb->fa", rot_w[:, p], pos_local[:, j])
    return rot_w, pos_w


def test_the_joint_chain_is_the_recursion_over_the_tree():
    rot = Rotation.random(5 * len(PARENTS), random_state=1).as_matrix().reshape(5, -1, 3, 3)
    pos = RNG.normal(size=(5, len(PARENTS), 3))
    want_rot, want_pos = _reference_chain(PARENTS, rot, pos)
    got_rot, got_pos = joint_chain(PARENTS.astype(np.int64), rot, pos)
    np.testing.assert_allclose(got_rot, want_rot, atol=1e-14)
    np.testing.assert_allclose(got_pos, want_pos, atol=1e-14)


def test_forward_kinematics_broadcasts_and_refuses_a_tree_out_of_order():
    rot = Rotation.random(len(PARENTS), random_state=2).as_matrix()           # (J, 3, 3)
    pos = RNG.normal(size=(2, 3, len(PARENTS), 3))                             # (2, 3, J, 3)
    rot_w, pos_w = forward_kinematics(PARENTS, rot, pos)
    assert rot_w.shape == (2, 3, len(PARENTS), 3, 3) and pos_w.shape == pos.shape
    want_rot, want_pos = _reference_chain(PARENTS, np.broadcast_to(rot, (6,) + rot.shape),
                                          pos.reshape(6, len(PARENTS), 3))
    np.testing.assert_allclose(pos_w.reshape(6, -1, 3), want_pos, atol=1e-14)
    np.testing.assert_allclose(rot_w.reshape(6, -1, 3, 3), want_rot, atol=1e-14)
    for bad in ([-1, 0, 3, 1], [0, 0, 1, 2], [-1, -1, 1, 2]):
        with pytest.raises(ValueError, match="earlier joint"):
            forward_kinematics(np.array(bad), np.eye(3)[None].repeat(4, 0), np.zeros((4, 3)))


def test_posed_rotations_compose_yaw_tilt_and_reference():
    num_joints, root, joints = 6, 1, np.array([2, 3, 5])
    reference = Rotation.random(num_joints, random_state=3).as_matrix()
    heading = RNG.uniform(-np.pi, np.pi, 4)
    features = RNG.normal(scale=0.7, size=(4, 2 + 3 * len(joints)))
    got = posed_rotations(reference, root, UP_AXIS_INDEX, heading, joints, features)
    up = np.zeros(3)
    up[UP_AXIS_INDEX] = 1.0
    for f in range(4):
        tilt = np.zeros(3)
        tilt[list(TILT_AXES)] = features[f, :2]
        want = reference.copy()
        want[root] = (Rotation.from_rotvec(heading[f] * up)
                      * Rotation.from_rotvec(tilt)).as_matrix()
        for k, j in enumerate(joints):
            w = features[f, 2 + 3 * k:5 + 3 * k]
            want[j] = reference[j] @ Rotation.from_rotvec(w).as_matrix()
        np.testing.assert_allclose(got[f], want, atol=1e-14)


def test_the_3d_gaussian_log_density_is_scipys():
    for _ in range(20):
        a = RNG.normal(size=(3, 3))
        cov = a @ a.T + RNG.uniform(1e-6, 1.0) * np.eye(3)
        err = RNG.normal(size=(4, 3))
        got = gaussian_log_density_3d(err, np.broadcast_to(cov, (4, 3, 3)).copy())
        np.testing.assert_allclose(got, multivariate_normal(np.zeros(3), cov).logpdf(err),
                                   rtol=1e-10)
