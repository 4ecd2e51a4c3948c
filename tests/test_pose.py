"""The pose representation: round trip, invariance to ground position and heading, static
joints, and the pose Jacobian against finite differences."""

import numpy as np

from solver.kinematics import forward_kinematics
from solver.pose import (NUM_GLOBAL, features_from_motion, layout_from_motions,
                         motion_from_features, pose_forward, pose_point_jacobian)
from solver.rotations import geodesic_angle, yaw_matrix
from solver.skeleton import Motion
from synthetic import random_motion

RNG = np.random.default_rng(11)


def test_round_trip_and_static_joints():
    motion, root, fixed, heading = random_motion()
    layout = layout_from_motions([motion])
    assert layout.body_root == root
    assert not layout.modelled[fixed] and not layout.modelled[root]
    assert layout.num_features == 2 + 3 * 3
    feats = features_from_motion(layout, motion)
    np.testing.assert_allclose(feats.heading_rad, heading, atol=1e-9)   # continuous, unwrapped
    back = motion_from_features(layout, feats, motion.fps)
    np.testing.assert_allclose(geodesic_angle(back.rot_local, motion.rot_local), 0.0, atol=1e-6)
    np.testing.assert_allclose(back.pos_local_m, motion.pos_local_m, atol=1e-12)


def test_static_joint_above_body_root():
    motion, root, fixed, _ = random_motion(static_top=True)
    # Like three Bandai takes: the non-rotating top joint carries some of the travel.
    pos = motion.pos_local_m.copy()
    pos[:, 0] += np.linspace(0, 2, motion.num_frames)[:, None] * [0, 0, 1]
    motion = Motion(motion.skeleton, motion.rot_local, pos, motion.fps)
    layout = layout_from_motions([motion])
    assert layout.body_root == 1
    back = motion_from_features(layout, features_from_motion(layout, motion), 30.0)
    _, p0 = forward_kinematics(motion.skeleton.parents, motion.rot_local, motion.pos_local_m)
    _, p1 = forward_kinematics(back.skeleton.parents, back.rot_local, back.pos_local_m)
    # The body and everything below it are where they were; the top joint is at rest.
    np.testing.assert_allclose(p1[:, 1:], p0[:, 1:], atol=1e-9)
    np.testing.assert_allclose(p1[:, 0], np.broadcast_to(motion.skeleton.offsets_m[0],
                                                         p1[:, 0].shape), atol=1e-12)


def test_features_ignore_ground_position_and_heading():
    motion, root, _, _ = random_motion()
    layout = layout_from_motions([motion])
    turn = yaw_matrix(1.3)
    rot = motion.rot_local.copy()
    pos = motion.pos_local_m.copy()
    rot[:, root] = turn @ rot[:, root]
    pos[:, root] = pos[:, root] @ turn.T + [3.0, 0.0, -7.0]
    moved = Motion(motion.skeleton, rot, pos, motion.fps)
    a = features_from_motion(layout, motion)
    b = features_from_motion(layout, moved)
    np.testing.assert_allclose(b.y, a.y, atol=1e-9)
    np.testing.assert_allclose(np.unwrap(b.heading_rad - a.heading_rad), 1.3, atol=1e-9)


def test_pose_jacobian_matches_finite_differences():
    motion, _, _, _ = random_motion()
    layout = layout_from_motions([motion])
    feats = features_from_motion(layout, motion)
    k = 17
    q = np.concatenate([feats.root_pos_world_m[k], [feats.heading_rad[k]], feats.y[k]])
    joints = np.array([4, 2, 0, 3])
    offsets = RNG.normal(size=(4, 3)) * 0.1

    def points(q):
        rw, pw = pose_forward(layout, q[:3], q[3], q[NUM_GLOBAL:])
        return pw[joints] + np.einsum("pab,pb->pa", rw[joints], offsets)

    p, jac = pose_point_jacobian(layout, q[:3], q[3], q[NUM_GLOBAL:], joints, offsets)
    np.testing.assert_allclose(p, points(q), atol=1e-12)
    eps = 1e-6
    numeric = np.stack([(points(q + eps * e) - points(q - eps * e)) / (2 * eps)
                        for e in np.eye(len(q))], axis=-1)
    np.testing.assert_allclose(jac, numeric, atol=1e-7)


def test_pose_jacobian_batched_over_frames():
    motion, _, _, _ = random_motion()
    layout = layout_from_motions([motion])
    f = features_from_motion(layout, motion)
    joints, offsets = np.array([4]), np.zeros((1, 3))
    p, jac = pose_point_jacobian(layout, f.root_pos_world_m, f.heading_rad, f.y, joints, offsets)
    p5, jac5 = pose_point_jacobian(layout, f.root_pos_world_m[5], f.heading_rad[5], f.y[5],
                                   joints, offsets)
    assert jac.shape == (motion.num_frames, 1, 3, NUM_GLOBAL + layout.num_features)
    np.testing.assert_allclose(jac[5], jac5, atol=1e-14)
    np.testing.assert_allclose(p[5], p5, atol=1e-14)


def _pose_bvh_round_trip(path):
    from runtime.formats.bvh import bvh_from_motion, format_bvh, load_bvh_motion, \
        motion_from_bvh, parse_bvh
    motion, bvh, unit = load_bvh_motion(path)
    layout = layout_from_motions([motion])
    feats = features_from_motion(layout, motion)
    rebuilt = motion_from_features(layout, feats, motion.fps)
    back = motion_from_bvh(parse_bvh(format_bvh(bvh_from_motion(rebuilt, bvh, unit))), unit)
    modelled_or_root = layout.modelled.copy()
    modelled_or_root[layout.body_root] = True
    angle = geodesic_angle(back.rot_local, motion.rot_local)
    np.testing.assert_array_less(angle[:, modelled_or_root], 1e-6)
    # Joints the layout holds fixed (never moving in this clip) stay within the static
    # tolerance of their fixed rotation.
    from solver.pose import STATIC_JOINT_TOLERANCE_RAD
    np.testing.assert_array_less(angle, STATIC_JOINT_TOLERANCE_RAD + 1e-6)


def test_pose_bvh_round_trip_bundled():
    from conftest import REPO_ROOT
    _pose_bvh_round_trip(REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh")


def test_pose_bvh_round_trip_bandai(mocap_dir):
    path = sorted((mocap_dir / "body" / "bandai22" / "walk").glob("*.bvh"))[0]
    _pose_bvh_round_trip(path)


def test_pose_orientation_jacobian_matches_finite_differences():
    from solver.pose import pose_orientation_jacobian
    from solver.rotations import rotvec_from_matrix
    motion, _, _, _ = random_motion()
    layout = layout_from_motions([motion])
    feats = features_from_motion(layout, motion)
    k = 9
    q = np.concatenate([feats.root_pos_world_m[k], [feats.heading_rad[k]], feats.y[k]])
    joints = np.array([4, 2, 0])

    def rots(q):
        rw, _ = pose_forward(layout, q[:3], q[3], q[NUM_GLOBAL:])
        return rw[joints]

    rot, jac = pose_orientation_jacobian(layout, q[:3], q[3], q[NUM_GLOBAL:], joints)
    np.testing.assert_allclose(rot, rots(q), atol=1e-12)
    eps = 1e-6
    numeric = np.stack([rotvec_from_matrix(rots(q + eps * e)
                                           @ np.swapaxes(rots(q - eps * e), -1, -2))
                        / (2 * eps) for e in np.eye(len(q))], axis=-1)
    np.testing.assert_allclose(jac, numeric, atol=1e-7)
