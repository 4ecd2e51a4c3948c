"""Every term of the MAP objective: analytic Jacobians against finite differences, and the
Levenberg-Marquardt solve meeting its constraints."""

import numpy as np
import pytest

from solver.constraints import (DEFAULT_WEIGHTS, BoneOrientation, ConstraintSet, Contact,
                                Distance, KeyFrames, PartialPose, PinholeCamera, PointPosition,
                                Projection, Retarget)
from solver.objective import PriorWeights, majoriser_at
from solver.rotations import geodesic_angle, matrix_from_rotvec
from solver.synthesis import (SolverSettings, build_setup, interpolate_keys, output_layout,
                              residual_groups, synthesise)
from solver.kinematics import forward_kinematics
from solver.model import TrainingSettings, train_model
from solver.pose import features_from_motion, layout_from_motions
from synthetic import random_motion

RNG = np.random.default_rng(2)
T = 24


@pytest.fixture(scope="module")
def model_and_truth():
    motions = [random_motion(frames=150)[0] for _ in range(4)]
    skel = motions[0].skeleton
    motions = [type(m)(skel, m.rot_local, m.pos_local_m, m.fps) for m in motions]
    layout = layout_from_motions(motions)
    feats = [features_from_motion(layout, m).y for m in motions]
    model = train_model(layout, feats, TrainingSettings(order=2, num_controls=3,
                                                        num_components=2, ridge=0.0))
    truth = random_motion(frames=T)[0]
    truth = type(truth)(skel, truth.rot_local, truth.pos_local_m, truth.fps)
    return model, truth


def every_constraint(truth, with_keys=True):
    skel = truth.skeleton
    frames = np.array([3, 10, 17])
    rot_world, pos_world = forward_kinematics(skel.parents, truth.rot_local, truth.pos_local_m)
    hand, spine, arm = skel.index("Hand"), skel.index("Spine"), skel.index("Arm")
    offset = np.array([0.05, -0.02, 0.1])
    cam = PinholeCamera(np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]]),
                        matrix_from_rotvec(np.array([0.1, -0.2, 0.05])), np.array([0.1, -0.5, 4.0]))
    hand_world = pos_world[frames, hand] + np.einsum("fab,b->fa", rot_world[frames, hand], offset)
    h = (hand_world @ cam.world2cam_rot.T + cam.world2cam_t_m) @ cam.intrinsics.T
    keys = KeyFrames(np.array([0, 12, T - 1]), truth.rot_local[[0, 12, T - 1]],
                     truth.pos_local_m[[0, 12, T - 1], 0]) if with_keys else None
    return ConstraintSet(
        T, 30.0, keyframes=keys,
        poses=(PartialPose(frames[:2], np.array([arm, spine]),
                           truth.rot_local[frames[:2]][:, [arm, spine]]),),
        positions=(PointPosition(hand, offset, frames, hand_world + 0.01),
                   PointPosition(0, np.zeros(3), np.arange(T), pos_world[:, 0], robust=True)),
        orientations=(BoneOrientation(spine, frames, rot_world[frames, spine]
                                      @ matrix_from_rotvec(np.array([0.1, 0, 0]))),),
        joint_angles=(PartialPose(frames[1:], np.array([arm]),
                                  truth.rot_local[frames[1:]][:, [arm]],
                                  weight=DEFAULT_WEIGHTS["joint_angle"]),),
        distances=(Distance(hand, offset, spine, np.zeros(3), frames,
                            np.full(3, 0.3)),),
        projections=(Projection(hand, offset, cam, frames, h[:, :2] / h[:, 2:] + 2.0),),
        contacts=(Contact(hand, offset, 5, 9, ground_height_m=0.1),),
        retarget=Retarget(truth.rot_local, weight=0.5),
    )


@pytest.mark.parametrize("with_keys", [True, False])
def test_every_term_jacobian_matches_finite_differences(model_and_truth, with_keys):
    model, truth = model_and_truth
    cs = every_constraint(truth, with_keys)
    setup, v0 = build_setup(model, truth.skeleton, cs, PriorWeights())
    v = v0 + 0.05 * RNG.normal(size=v0.shape)
    major = majoriser_at(setup, v)
    robust = {1: np.linspace(0.5, 1.0, T)}
    groups = residual_groups(setup, v, major, True, robust)
    names = {name for name, _ in groups}
    expected = {"dynamics", "root", "pose", "position", "orientation", "joint_angle",
                "distance", "projection", "contact", "retarget"}
    expected |= {"keyframes"} if with_keys else {"initial_state"}
    assert names == expected
    eps = 1e-6
    # residual_groups lists its groups in a fixed order: compare group gi with group gi.
    for gi, (name, g) in enumerate(groups):
        for row in RNG.choice(len(g.frames), size=min(3, len(g.frames)), replace=False):
            for a, frame in enumerate(g.frames[row]):
                if frame < 0:
                    continue
                for col in RNG.choice(v.shape[1], size=6, replace=False):
                    dv = np.zeros_like(v)
                    dv[frame, col] = eps
                    rp = residual_groups(setup, v + dv, major, False, robust)[gi][1]
                    rm = residual_groups(setup, v - dv, major, False, robust)[gi][1]
                    numeric = (rp.residuals[row] - rm.residuals[row]) / (2 * eps)
                    np.testing.assert_allclose(g.jacobians[row, :, a, col], numeric,
                                               rtol=1e-4, atol=1e-5,
                                               err_msg=f"{name} frame {frame} col {col}")


def test_solve_meets_key_frames_and_lowers_the_objective():
    """The bundled default model on the bundled held-out take."""
    from conftest import REPO_ROOT
    from runtime.formats.bvh import load_bvh_motion
    from solver.model_file import load_model
    model = load_model(REPO_ROOT / "runtime" / "data" / "default_model.npz")
    truth, _, _ = load_bvh_motion(REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh")
    frames = 40
    truth = truth.frames(0, frames)
    kf = np.array([0, 13, 26, 39])
    keys = KeyFrames(kf, truth.rot_local[kf], truth.pos_local_m[kf, 0])
    cs = ConstraintSet(frames, 30.0, keyframes=keys)
    result = synthesise(model, truth.skeleton, cs, SolverSettings())
    assert result.motion.num_frames == frames
    assert np.all(np.diff(result.objective) < 0)
    assert result.iterations <= 30
    layout = output_layout(model, truth.skeleton)
    moving = np.flatnonzero(layout.modelled)
    key_error = geodesic_angle(result.motion.rot_local[kf][:, moving],
                               truth.rot_local[kf][:, moving])
    assert np.degrees(key_error).max() < 0.5
    np.testing.assert_allclose(result.motion.pos_local_m[kf, 0], keys.root_pos_world_m,
                               atol=2e-3)


@pytest.mark.parametrize("space", ["pose", "pca"])
def test_baselines_meet_their_keys_with_a_full_control_model(space):
    """With du = dx nothing is left outside the controls (sigma_perp = 0): the baselines'
    smoothness is then weighted by the mean innovation variance, and the keys still hold
    (with 1 / sigma_perp^2 they drowned: 16 degrees off at any number of keys)."""
    from conftest import REPO_ROOT
    from runtime.formats.bvh import load_bvh_motion
    from runtime.offline.training import load_clips, train_from_clips
    from solver.baselines import smoothness_model, smoothness_variance
    clips = load_clips([REPO_ROOT / "recordings" / "mocap" / "walk"], 30.0, quiet=True)
    model = train_from_clips(clips, TrainingSettings(control_energy=1.0, num_components=1,
                                                     ridge=0.0), quiet=True)
    assert model.num_controls == model.num_states
    assert model.dynamics.residual_variance_perp == 0.0
    assert smoothness_variance(model) > 0
    truth, _, _ = load_bvh_motion(REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh")
    truth = truth.frames(0, 40)
    kf = np.array([0, 13, 26, 39])
    keys = KeyFrames(kf, truth.rot_local[kf], truth.pos_local_m[kf, 0])
    result = synthesise(smoothness_model(model, space), truth.skeleton,
                        ConstraintSet(40, 30.0, keyframes=keys), SolverSettings())
    moving = np.flatnonzero(output_layout(model, truth.skeleton).modelled)
    key_error = geodesic_angle(result.motion.rot_local[kf][:, moving],
                               truth.rot_local[kf][:, moving])
    assert np.degrees(key_error).max() < 1.0


def test_interpolation_baseline_passes_through_keys(model_and_truth):
    model, truth = model_and_truth
    keys = KeyFrames(np.array([2, 9, 20]), truth.rot_local[[2, 9, 20]],
                     truth.pos_local_m[[2, 9, 20], 0])
    layout = output_layout(model, truth.skeleton)
    interp = interpolate_keys(layout, keys, T, 30.0)
    np.testing.assert_allclose(geodesic_angle(interp.rot_local[[2, 9, 20]], keys.rot_local), 0,
                               atol=1e-7)
    # Held before the first key and after the last.
    np.testing.assert_allclose(interp.rot_local[0], keys.rot_local[0], atol=1e-12)
    np.testing.assert_allclose(interp.pos_local_m[-1, 0], keys.root_pos_world_m[-1])
    # Halfway between two keys: half the angle.
    between = geodesic_angle(keys.rot_local[0], keys.rot_local[1])
    moving = between > 1e-3
    half = geodesic_angle(keys.rot_local[0], interp.rot_local[5])[moving] / between[moving]
    np.testing.assert_allclose(half, 3 / 7, atol=1e-9)


def test_spline_unknowns_solve_the_same_problem():
    """With a knot every 2 frames the solve still meets the keys; the motion is smooth."""
    from conftest import REPO_ROOT
    from runtime.formats.bvh import load_bvh_motion
    from solver.model_file import load_model
    model = load_model(REPO_ROOT / "runtime" / "data" / "default_model.npz")
    truth, _, _ = load_bvh_motion(REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh")
    truth = truth.frames(0, 40)
    kf = np.array([0, 13, 26, 39])
    cs = ConstraintSet(40, 30.0, keyframes=KeyFrames(kf, truth.rot_local[kf],
                                                     truth.pos_local_m[kf, 0]))
    result = synthesise(model, truth.skeleton, cs, SolverSettings(spline_spacing=2))
    assert np.all(np.diff(result.objective) < 0)
    layout = output_layout(model, truth.skeleton)
    moving = np.flatnonzero(layout.modelled)
    error = geodesic_angle(result.motion.rot_local[kf][:, moving], truth.rot_local[kf][:, moving])
    assert np.degrees(error).max() < 2.0


def test_the_mixture_dynamics_normal_blocks_are_their_jacobians_products(model_and_truth):
    # `dynamics_residuals` gives a mixture innovation density's J^T J as a responsibility-
    # weighted sum of the components' L^T Sigma_k^-1 L; it must be what the Jacobians give
    from dataclasses import replace

    from solver.banded import NormalEquations
    from solver.objective import dynamics_residuals
    model, truth = model_and_truth
    assert model.calibration.innovation_prior.num_components > 1
    setup, v0 = build_setup(model, truth.skeleton, every_constraint(truth), PriorWeights())
    v = v0 + 0.05 * RNG.standard_normal(v0.shape)
    groups = dynamics_residuals(setup, v, majoriser_at(setup, v))
    assert groups.normal_mixture is not None
    bandwidth = groups.frames.shape[1] - 1
    fast = NormalEquations(setup.num_frames, setup.frame_size, bandwidth)
    fast.add(groups)
    plain = NormalEquations(setup.num_frames, setup.frame_size, bandwidth)
    plain.add(replace(groups, normal_mixture=None))
    scale = np.abs(plain.blocks).max()
    assert scale > 0
    np.testing.assert_allclose(fast.blocks, plain.blocks, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(fast.gradient, plain.gradient)
