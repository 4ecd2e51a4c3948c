"""The yardstick of issue 17: per-frame PCA-IK, a floor every prior-based solver should clearly
beat.

The issue's definition, and how each clause is read here:

Model
    a PCA of the non-root joints' local rotation vectors over the training walks, keeping 95 %
    of the variance (`fit_yardstick_pca`). A frame's feature is the (J-1)*3 vector of
    ``rotvec_from_matrix(rot_local[1:])`` (angle in [0, pi], no unwrapping); the PCA is the SVD
    of the frames centred on their mean, the fewest leading components whose eigenvalues hold
    at least `VARIANCE_KEPT` of the total, and ``sigma_c`` the standard deviation of each
    component's coefficient over the training frames (singular value / sqrt(N - 1)). On the
    shared CMU-skeleton walks (all five subjects) that is 22 components, as the issue says; a
    leave-one-subject-out fold keeps 12-21.
Unknowns
    per frame ``x = [t (3), r (3), c (K)]``: the root joint's world position (metres; it is the
    root's local translation), the root's world rotation vector (``rot_local[0] = exp(r)``,
    left unbounded so that it stays continuous from frame to frame) and the PCA coefficients;
    joint j > 0 has ``rot_local[j] = exp(mean[j] + (c @ basis)[j])`` and its local translation
    is the skeleton's offset.
Cost, per frame
    ``0.5 * |residuals|^2`` over three blocks: the marker positions minus the observed ones
    (metres; NaN markers are left out), ``DAMPING * (x - x_{t-1})`` towards the previous frame's
    solution (all of x, in its own units; the first frame has none) and ``PRIOR * c / sigma_c``.
    Plain least squares, no robust loss: swapped labels pull the pose as any marker does.
Solver
    Levenberg-Marquardt per frame with the analytic Jacobian (`residuals_and_jacobian`: the
    translation's is the identity, a rotation vector w_j's is
    ``-skew(p - o_j) @ rot_world[j] @ right_jacobian(w_j)`` on the chains above each marker,
    the coefficients' that times the basis; checked against finite differences in
    tests/test_yardstick.py). Normal equations ``(A + lambda * diag(A)) dx = -g`` with
    ``A = J^T J``, ``g = J^T r`` (Marquardt's scaling; diagonal entries floored at
    `DIAGONAL_FLOOR` for directions no residual sees), lambda starting at `LAMBDA_START`,
    divided by 10 after a step that lowers the cost and multiplied by 10 (up to `MAX_TRIES`
    times per iteration) after one that does not; lambda starts afresh in every solve. At most
    `MAX_ITERATIONS` iterations (one Jacobian each) per warm-started frame (they take 6-7 on
    average), `FIRST_FRAME_ITERATIONS` for each of the first frame's four solves from the mean
    pose (at 20 these stop short of their minimum on some held-out walks); a solve stops
    earlier when an accepted step lowers the cost by less than `RELATIVE_DECREASE` of it
    (1e-10 instead changes the joint error by less than 0.001 mm), when no try lowers it, or
    when the gradient's largest entry is below `GRADIENT_TOL`.
Start
    each frame warm-starts from the previous frame's solution. The first frame starts from
    "the rest pose" read as the PCA mean pose (c = 0: identity local rotations are in general
    not in the model's span; the mean is the model's own rest), its root at the hips marker --
    the marker on the root joint's centre if the set has one and it is seen (six joint
    centres), else the mean of the seen markers on the root joint (cmu41: the four waist
    markers, whose centre is 0.5 cm from the Hips joint on the bundled skeleton), else the
    mean of all seen markers, else the origin -- and the best of four headings: 0, 90, 180 and
    270 degrees about +Y (``r = (0, h, 0)``), each solved as above, the lowest final cost kept.

The issue measured it at 1.81 cm / 15.5 deg per joint, jitter 1.09x the truth, marked joints
0.18 cm from exact markers (three held-out walks, six clean joint-centre markers, the
performer's own skeleton). `bench.live.bench_live` runs it as the method ``yardstick``, the PCA
fitted per fold on the training subjects' walks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.kinematics import ancestor_mask, forward_kinematics, points_world
from solver.rotations import matrix_from_rotvec, right_jacobian, rotvec_from_matrix
from solver.skeleton import Motion, Skeleton

#: Fraction of the training variance the PCA keeps.
VARIANCE_KEPT = 0.95
#: Weight of ``x - x_{t-1}`` (damping towards the previous frame).
DAMPING = 0.01
#: Weight of ``c / sigma_c`` (coefficient prior).
PRIOR = 0.005
#: Headings (degrees about +Y) the first frame is solved from.
START_HEADINGS_DEG = (0.0, 90.0, 180.0, 270.0)
#: Levenberg-Marquardt: iteration caps (one Jacobian each; a warm-started frame, and each of
#: the first frame's four solves from the mean pose), tries per iteration, the start of
#: lambda, the floor of diag(J^T J), and the stopping tolerances.
MAX_ITERATIONS = 20
FIRST_FRAME_ITERATIONS = 50
MAX_TRIES = 10
LAMBDA_START = 1e-3
DIAGONAL_FLOOR = 1e-12
RELATIVE_DECREASE = 1e-6
GRADIENT_TOL = 1e-12
FPS = 30.0


@dataclass(frozen=True, eq=False)
class YardstickPca:
    """The yardstick's pose model.

    mean_rotvec : (J-1, 3) mean local rotation vector of each non-root joint, radians
    basis : (K, (J-1)*3) orthonormal rows, the principal directions (joint-major, xyz)
    sigma_c : (K,) standard deviation of each coefficient over the training frames
    variance_kept : fraction of the training variance the K components hold
    """

    mean_rotvec: np.ndarray
    basis: np.ndarray
    sigma_c: np.ndarray
    variance_kept: float

    @property
    def num_components(self) -> int:
        return len(self.sigma_c)

    def rotvecs(self, c: np.ndarray) -> np.ndarray:
        """Non-root local rotation vectors (..., J-1, 3) of coefficients (..., K)."""
        c = np.asarray(c, dtype=float)
        return self.mean_rotvec + (c @ self.basis).reshape(c.shape[:-1] + self.mean_rotvec.shape)

    def coefficients(self, rot_local: np.ndarray) -> np.ndarray:
        """Coefficients (..., K) of poses (..., J, 3, 3): the projection onto the basis."""
        w = rotvec_from_matrix(np.asarray(rot_local)[..., 1:, :, :])
        lead = w.shape[:-2]
        return (w - self.mean_rotvec).reshape(lead + (-1,)) @ self.basis.T


def fit_yardstick_pca(motions, variance: float = VARIANCE_KEPT) -> YardstickPca:
    """The PCA of the non-root joints' local rotation vectors over every frame of ``motions``
    (one joint tree), keeping the fewest components that hold ``variance`` of the variance."""
    motions = list(motions)
    if not motions:
        raise ValueError("the yardstick's PCA needs at least one motion")
    joints = {m.skeleton.num_joints for m in motions}
    if len(joints) != 1:
        raise ValueError(f"the motions disagree on the joint count: {sorted(joints)}")
    frames = np.concatenate([rotvec_from_matrix(m.rot_local[:, 1:]).reshape(m.num_frames, -1)
                             for m in motions])
    if len(frames) < 2:
        raise ValueError("the yardstick's PCA needs at least two frames")
    mean = frames.mean(axis=0)
    _, s, vt = np.linalg.svd(frames - mean, full_matrices=False)
    energy = s ** 2
    if not energy.sum() > 0:
        raise ValueError("the yardstick's PCA needs motions whose poses vary")
    share = np.cumsum(energy) / energy.sum()
    k = int(np.searchsorted(share, variance - 1e-12) + 1)
    k = min(k, len(s))
    return YardstickPca(mean_rotvec=mean.reshape(-1, 3), basis=vt[:k].copy(),
                        sigma_c=s[:k] / np.sqrt(len(frames) - 1),
                        variance_kept=float(share[k - 1]))


# --- one frame --------------------------------------------------------------------------------

def residuals_and_jacobian(pca: YardstickPca, skeleton: Skeleton, marker_joints: np.ndarray,
                           marker_offsets_m: np.ndarray, observed_m: np.ndarray,
                           x: np.ndarray, previous: np.ndarray | None,
                           jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """The frame's residual vector (module docstring: seen markers' xyz, then damping if
    ``previous`` is given, then the prior) and its Jacobian with respect to ``x``
    (None unless ``jacobian``). ``observed_m``: (M, 3), NaN rows are left out."""
    seen = ~np.any(np.isnan(observed_m), axis=1)
    joints = np.asarray(marker_joints)[seen]
    offsets = np.asarray(marker_offsets_m, dtype=float)[seen]
    k = pca.num_components
    w = np.concatenate([x[None, 3:6], pca.rotvecs(x[6:])])                # (J, 3)
    rot_local = matrix_from_rotvec(w)
    pos_local = np.array(skeleton.offsets_m, dtype=float)
    pos_local[0] = x[:3]
    rot_w, pos_w = forward_kinematics(skeleton.parents, rot_local, pos_local)
    points = points_world(rot_w, pos_w, joints, offsets)                  # (P, 3)
    blocks = [(points - observed_m[seen]).ravel()]
    if previous is not None:
        blocks.append(DAMPING * (x - previous))
    blocks.append(PRIOR * x[6:] / pca.sigma_c)
    r = np.concatenate(blocks)
    if not jacobian:
        return r, None
    n = len(x)
    jac = np.zeros((len(r), n))
    if len(joints):
        # d p / d w_j = -skew(p - o_j) @ rot_world[j] @ right_jacobian(w_j), j on p's chain.
        frame = rot_w @ right_jacobian(w)                                 # (J, 3, 3)
        lever = points[:, None, :] - pos_w[None, :, :]                    # (P, J, 3)
        cols = np.swapaxes(frame, -1, -2)[None]                           # (1, J, 3b, 3a)
        dw = np.cross(cols, lever[:, :, None, :])                         # (P, J, 3b, 3a)
        dw = dw * ancestor_mask(skeleton.parents)[joints][:, :, None, None]
        dw = np.moveaxis(dw, -1, -3)                                      # (P, 3a, J, 3b)
        m = 3 * len(joints)
        jac[:m, 0:3] = np.tile(np.eye(3), (len(joints), 1))
        jac[:m, 3:6] = dw[:, :, 0, :].reshape(m, 3)
        basis = pca.basis.reshape(k, -1, 3)                               # (K, J-1, 3)
        jac[:m, 6:] = np.einsum("pajb,kjb->pak", dw[:, :, 1:, :], basis).reshape(m, k)
    row = 3 * len(joints)
    if previous is not None:
        jac[row:row + n] = DAMPING * np.eye(n)
        row += n
    jac[row:, 6:] = np.diag(PRIOR / pca.sigma_c)
    return r, jac


def solve_frame(pca: YardstickPca, skeleton: Skeleton, marker_joints, marker_offsets_m,
                observed_m: np.ndarray, start: np.ndarray, previous: np.ndarray | None,
                max_iterations: int = MAX_ITERATIONS) -> tuple[np.ndarray, float, int]:
    """Levenberg-Marquardt on one frame from ``start`` (module docstring), damped towards
    ``previous`` (None: no damping term): the solution, its cost (0.5 |r|^2) and the
    iterations taken."""
    def evaluate(x, jac=True):
        return residuals_and_jacobian(pca, skeleton, marker_joints, marker_offsets_m,
                                      observed_m, x, previous, jac)

    x = np.array(start, dtype=float)
    r, jac = evaluate(x)
    cost = 0.5 * float(r @ r)
    lam = LAMBDA_START
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        g = jac.T @ r
        if np.max(np.abs(g)) < GRADIENT_TOL:
            break
        a = jac.T @ jac
        scale = np.maximum(np.diag(a), DIAGONAL_FLOOR)
        accepted = False
        for _ in range(MAX_TRIES):
            step = np.linalg.solve(a + lam * np.diag(scale), -g)
            x_new = x + step
            r_new, _ = evaluate(x_new, jac=False)
            cost_new = 0.5 * float(r_new @ r_new)
            if cost_new < cost:
                accepted = True
                break
            lam *= 10.0
        if not accepted:
            break
        decrease = cost - cost_new
        x, cost = x_new, cost_new
        lam = max(lam / 10.0, 1e-12)
        if decrease <= RELATIVE_DECREASE * cost_new:
            break
        r, jac = evaluate(x)
    return x, cost, iterations


def hips_start(marker_joints, marker_offsets_m, observed_m: np.ndarray) -> np.ndarray:
    """The first frame's root position (module docstring: the hips marker, else ...)."""
    joints = np.asarray(marker_joints)
    seen = ~np.any(np.isnan(observed_m), axis=1)
    on_root = joints == 0
    centre = on_root & ~np.any(np.asarray(marker_offsets_m), axis=1)
    for pick in (seen & centre, seen & on_root, seen):
        if pick.any():
            return observed_m[pick].mean(axis=0)
    return np.zeros(3)


def solve_yardstick_variables(pca: YardstickPca, skeleton: Skeleton, marker_joints,
                              marker_offsets_m, markers_world_m: np.ndarray
                              ) -> tuple[np.ndarray, np.ndarray]:
    """Every frame's unknowns (T, 6 + K) and LM iterations (T,), frame after frame."""
    markers = np.asarray(markers_world_m, dtype=float)
    if markers.ndim != 3 or markers.shape[1:] != (len(marker_joints), 3):
        raise ValueError(f"markers must be (T, {len(marker_joints)}, 3), got {markers.shape}")
    k = pca.num_components
    out = np.zeros((len(markers), 6 + k))
    iterations = np.zeros(len(markers), dtype=np.int64)
    previous = None
    for t, observed in enumerate(markers):
        if previous is None:
            best = None
            for heading in np.radians(START_HEADINGS_DEG):
                start = np.zeros(6 + k)
                start[:3] = hips_start(marker_joints, marker_offsets_m, observed)
                start[4] = heading
                x, cost, its = solve_frame(pca, skeleton, marker_joints, marker_offsets_m,
                                           observed, start, None, FIRST_FRAME_ITERATIONS)
                if best is None or cost < best[1]:
                    best = (x, cost, its)
            x, _, its = best
        else:
            x, _, its = solve_frame(pca, skeleton, marker_joints, marker_offsets_m,
                                    observed, previous, previous)
        out[t], iterations[t] = x, its
        previous = x
    return out, iterations


def motion_from_yardstick(pca: YardstickPca, skeleton: Skeleton, variables: np.ndarray,
                          fps: float = FPS) -> Motion:
    """The `Motion` of the unknowns (T, 6 + K)."""
    variables = np.asarray(variables, dtype=float)
    w = np.concatenate([variables[:, None, 3:6], pca.rotvecs(variables[:, 6:])], axis=1)
    pos = np.repeat(np.asarray(skeleton.offsets_m, dtype=float)[None], len(variables), axis=0)
    pos[:, 0] = variables[:, :3]
    return Motion(skeleton, matrix_from_rotvec(w), pos, fps)


def solve_yardstick(pca: YardstickPca, skeleton: Skeleton, marker_joints, marker_offsets_m,
                    markers_world_m: np.ndarray, fps: float = FPS) -> Motion:
    """The yardstick's motion of a marker track (T, M, 3), NaN = missing; markers ride on
    ``marker_joints`` (M,) at ``marker_offsets_m`` (M, 3) in their joints' frames."""
    variables, _ = solve_yardstick_variables(pca, skeleton, marker_joints, marker_offsets_m,
                                             markers_world_m)
    return motion_from_yardstick(pca, skeleton, variables, fps)
