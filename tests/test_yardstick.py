"""Issue 17's yardstick (`bench.yardstick`): the PCA, the per-frame Levenberg-Marquardt, NaN
markers and the damping towards the previous frame."""

from __future__ import annotations

import numpy as np
import pytest

from bench import yardstick as ys
from runtime.formats.bvh import load_bvh_motion
from runtime.types.marker_set import load_marker_set
from solver.kinematics import forward_kinematics, points_world
from solver.rotations import matrix_from_rotvec, rotvec_from_matrix, yaw_matrix
from solver.skeleton import Motion
from tests.conftest import REPO_ROOT, SIX_JOINTS, TAKE

WALKS = REPO_ROOT / "recordings" / "mocap" / "walk"


@pytest.fixture(scope="module")
def walks() -> list[Motion]:
    """The bundled training walks (CMU 131, HDM05 bd, bk, dg; CMU 05 is held out)."""
    return [load_bvh_motion(p)[0] for p in sorted(WALKS.glob("*.bvh"))]


@pytest.fixture(scope="module")
def pca(walks) -> ys.YardstickPca:
    return ys.fit_yardstick_pca(walks)


@pytest.fixture(scope="module")
def take() -> Motion:
    return load_bvh_motion(TAKE)[0]


def in_span(pca: ys.YardstickPca, motion: Motion) -> Motion:
    """``motion`` with its non-root rotations projected into the PCA span and scaled to within
    one sigma_c (the coefficient prior's bias grows with |c / sigma_c|: 3.8 mm at the take's
    own 3.3 sigma)."""
    c = pca.coefficients(motion.rot_local)
    c = c / max(1.0, float(np.max(np.abs(c / pca.sigma_c))))
    rot = motion.rot_local.copy()
    rot[:, 1:] = matrix_from_rotvec(pca.rotvecs(c))
    return Motion(motion.skeleton, rot, motion.pos_local_m, motion.fps)


def turned(motion: Motion, heading_rad: float) -> Motion:
    """``motion`` turned by ``heading_rad`` about +Y about the world origin."""
    turn = yaw_matrix(np.asarray(heading_rad))
    rot, pos = motion.rot_local.copy(), motion.pos_local_m.copy()
    rot[:, 0] = turn @ rot[:, 0]
    pos[:, 0] = pos[:, 0] @ turn.T
    return Motion(motion.skeleton, rot, pos, motion.fps)


def joint_markers(motion: Motion, names=SIX_JOINTS) -> tuple[np.ndarray, np.ndarray]:
    """Marker joints (M,) on the joint centres and their tracks (T, M, 3)."""
    joints = np.array([motion.skeleton.index(n) for n in names])
    _, pos_w = forward_kinematics(motion.skeleton.parents, motion.rot_local, motion.pos_local_m)
    return joints, pos_w[:, joints]


def test_pca_keeps_95_percent_with_the_fewest_components(walks, pca):
    frames = np.concatenate([rotvec_from_matrix(m.rot_local[:, 1:]).reshape(m.num_frames, -1)
                             for m in walks])
    centred = frames - frames.mean(axis=0)
    coeffs = centred @ pca.basis.T
    total = float(np.sum(centred ** 2))
    kept = float(np.sum(coeffs ** 2)) / total
    fewer = float(np.sum(coeffs[:, :-1] ** 2)) / total
    assert kept >= 0.95, f"the PCA keeps {100 * kept:.2f} % of the variance, not 95 %"
    assert fewer < 0.95, \
        f"{pca.num_components - 1} components already keep {100 * fewer:.2f} %; " \
        "the PCA is not the smallest"
    assert abs(kept - pca.variance_kept) < 1e-9, "variance_kept disagrees with the basis"
    orthonormal = np.allclose(pca.basis @ pca.basis.T, np.eye(pca.num_components), atol=1e-10)
    assert orthonormal, "the basis rows are not orthonormal"
    assert np.allclose(pca.sigma_c, coeffs.std(axis=0, ddof=1), rtol=1e-9), \
        "sigma_c is not the standard deviation of the training coefficients"
    assert 5 <= pca.num_components <= 40, f"{pca.num_components} components is implausible"


def test_jacobian_matches_finite_differences(pca, take):
    skel = take.skeleton
    joints = np.array([skel.index(n) for n in SIX_JOINTS])
    offsets = np.array([[0.0, 0.0, 0.0], [0.02, 0.1, 0.0], [0.0, -0.05, 0.03],
                        [0.01, 0.0, 0.0], [0.0, 0.0, 0.0], [0.03, -0.02, 0.05]])
    rng = np.random.default_rng(4)
    x = np.concatenate([[0.3, 0.9, -0.2], [0.2, 2.5, -0.1],
                        rng.normal(0, 1, pca.num_components) * pca.sigma_c])
    previous = x + rng.normal(0, 0.05, len(x))
    observed = rng.normal(0, 0.5, (len(joints), 3)) + [0.3, 0.9, -0.2]
    observed[1] = np.nan
    r, jac = ys.residuals_and_jacobian(pca, skel, joints, offsets, observed, x, previous)
    assert r.shape == (3 * 5 + len(x) + pca.num_components,), "wrong residual layout"
    step = 1e-6
    numeric = np.empty_like(jac)
    for i in range(len(x)):
        dx = np.zeros(len(x))
        dx[i] = step
        plus, _ = ys.residuals_and_jacobian(pca, skel, joints, offsets, observed, x + dx,
                                            previous, jacobian=False)
        minus, _ = ys.residuals_and_jacobian(pca, skel, joints, offsets, observed, x - dx,
                                             previous, jacobian=False)
        numeric[:, i] = (plus - minus) / (2 * step)
    worst = float(np.max(np.abs(numeric - jac)))
    assert worst < 1e-7, f"analytic Jacobian off the finite differences by {worst:.2e}"


@pytest.mark.parametrize("heading_deg", [0.0, 180.0])
def test_exact_markers_of_an_in_span_pose_are_met(pca, take, heading_deg):
    truth = turned(in_span(pca, take.frames(0, 4)), np.radians(heading_deg))
    joints, markers = joint_markers(truth)
    offsets = np.zeros((len(joints), 3))
    x, _ = ys.solve_yardstick_variables(pca, truth.skeleton, joints, offsets, markers)
    solved = ys.motion_from_yardstick(pca, truth.skeleton, x, truth.fps)
    assert solved.rot_local.shape == truth.rot_local.shape, "wrong output shape"
    _, got = joint_markers(solved)
    worst_mm = 1000 * float(np.max(np.linalg.norm(got - markers, axis=-1)))
    assert worst_mm < 1.0, \
        f"turned {heading_deg:g} deg: a marked joint is {worst_mm:.2f} mm from its exact marker"
    # The first frame (no damping) is at a minimum no worse than the truth's own unknowns.
    x_truth = np.concatenate([truth.pos_local_m[0, 0], rotvec_from_matrix(truth.rot_local[0, 0]),
                              pca.coefficients(truth.rot_local[0])])
    cost = [0.5 * float(r @ r) for r in (
        ys.residuals_and_jacobian(pca, truth.skeleton, joints, offsets, markers[0], v, None,
                                  jacobian=False)[0] for v in (x[0], x_truth))]
    assert cost[0] <= cost[1] * (1 + 1e-6), \
        f"turned {heading_deg:g} deg: the first frame's " \
        f"cost {cost[0]:.3e} is above the truth's " \
        f"{cost[1]:.3e}"


def test_first_frame_is_solved_whichever_way_the_performer_faces(pca, take):
    """The best of four headings: the take's first frame under the 41 CMU markers, turned
    by 180 degrees, ends at the unturned solve's cost (from heading 0 alone the turned frame
    stops in a local minimum some 20 times higher)."""
    marker_set = load_marker_set(REPO_ROOT / "recordings" / "markersets" / "cmu41.toml",
                                 take.skeleton)
    costs = []
    for heading in (0.0, np.pi):
        truth = turned(take.frames(0, 1), heading)
        rot_w, pos_w = forward_kinematics(truth.skeleton.parents, truth.rot_local,
                                          truth.pos_local_m)
        markers = points_world(rot_w, pos_w, marker_set.joints, marker_set.offsets_m)
        x, _ = ys.solve_yardstick_variables(pca, truth.skeleton, marker_set.joints,
                                            marker_set.offsets_m, markers)
        r, _ = ys.residuals_and_jacobian(pca, truth.skeleton, marker_set.joints,
                                         marker_set.offsets_m, markers[0], x[0], None,
                                         jacobian=False)
        costs.append(0.5 * float(r @ r))
    assert abs(costs[1] - costs[0]) < 1e-3 * costs[0], \
        f"turned by 180 deg the first frame ends at cost {costs[1]:.4e}, facing the other " \
        f"way at {costs[0]:.4e}"


def test_nan_markers_drop_out(pca, take):
    truth = take.frames(0, 3)
    joints, markers = joint_markers(truth)
    offsets = np.zeros((len(joints), 3))
    gone = SIX_JOINTS.index("LeftHand")
    with_nan = markers.copy()
    with_nan[:, gone] = np.nan
    keep = np.array([i for i in range(len(joints)) if i != gone])
    a = ys.solve_yardstick(pca, truth.skeleton, joints, offsets, with_nan, truth.fps)
    b = ys.solve_yardstick(pca, truth.skeleton, joints[keep], offsets[keep], markers[:, keep],
                           truth.fps)
    assert np.all(np.isfinite(a.rot_local)) and np.all(np.isfinite(a.pos_local_m)), \
        "a NaN marker made the solution non-finite"
    diff = float(np.max(np.abs(a.rot_local - b.rot_local)))
    assert diff < 1e-12, f"a NaN marker is not the same as no marker (rotations differ by {diff})"
    sparse = markers.copy()
    sparse[1:3, [0, 3]] = np.nan
    c = ys.solve_yardstick(pca, truth.skeleton, joints, offsets, sparse, truth.fps)
    assert np.all(np.isfinite(c.rot_local)), "scattered NaN markers gave a non-finite pose"


def test_an_unseen_frame_is_held_by_the_damping(pca, take):
    """With every marker missing only the damping and the prior act: the root stays where it
    was and each coefficient shrinks by DAMPING^2 / (DAMPING^2 + PRIOR^2 / sigma_c^2). Without
    the damping term the coefficients would go to zero (the mean pose)."""
    truth = take.frames(0, 4)
    joints, markers = joint_markers(truth)
    markers[2:] = np.nan
    x, _ = ys.solve_yardstick_variables(pca, truth.skeleton, joints,
                                        np.zeros((len(joints), 3)), markers)
    assert np.max(np.abs(x[2:, :6] - x[1, :6])) < 1e-12, \
        "the root moved in a frame with no marker"
    shrink = ys.DAMPING ** 2 / (ys.DAMPING ** 2 + ys.PRIOR ** 2 / pca.sigma_c ** 2)
    for t in (2, 3):
        expected = x[t - 1, 6:] * shrink
        err = float(np.max(np.abs(x[t, 6:] - expected)))
        scale = float(np.max(np.abs(expected)))
        assert scale > 1e-3, "the test pose has no coefficients to hold"
        assert err < 0.01 * scale, \
            f"frame {t}: coefficients off the damped optimum by {err:.2e} " \
            f"(of {scale:.2e})"


def test_previous_frame_pulls_a_partly_seen_frame(pca, take):
    """A frame that sees only the hips keeps the previous frame's limbs (up to the prior's
    shrink), instead of falling back to the mean pose as a frame with no history would."""
    truth = take.frames(0, 3)
    joints, markers = joint_markers(truth)
    markers[2, 1:] = np.nan
    x, _ = ys.solve_yardstick_variables(pca, truth.skeleton, joints,
                                        np.zeros((len(joints), 3)), markers)
    moved = float(np.linalg.norm(x[2, 6:] - x[1, 6:]))
    to_mean = float(np.linalg.norm(x[1, 6:]))
    assert moved < 0.9 * to_mean, \
        f"the hips-only frame's coefficients moved {moved:.3f} from " \
        f"the previous frame's, {to_mean:.3f} from the mean pose"


def test_bad_shapes_and_empty_input_are_refused(pca, take):
    with pytest.raises(ValueError, match="markers must be"):
        ys.solve_yardstick(pca, take.skeleton, np.array([0, 1]), np.zeros((2, 3)),
                           np.zeros((4, 3, 3)))
    with pytest.raises(ValueError, match="at least one motion"):
        ys.fit_yardstick_pca([])
