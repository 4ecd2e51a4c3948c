"""Posterior uncertainty (issue 17): the Gauss-Newton Hessian J^T J of the calibrated
objective at the solution is the inverse posterior covariance of the frame variables
(Laplace's approximation: the objective is a negative log-density of whitened residuals). A
frame's covariance is its block of the inverse; a joint's world-position covariance is that
block carried through the joint's Jacobian; its scale ``sigma_m`` is the square root of the
mean of the covariance's three diagonal entries (m).

Used by the live solver (`solver.horizon.RecedingHorizon.joint_sigma_m`, on its window's dense
normal matrix) and the offline one (`offline_joint_sigma_m`, on the block-banded one).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve, cho_solve_banded, cholesky_banded

from solver.banded import NormalEquations
from solver.model import Pca
from solver.pose import NUM_GLOBAL, PoseLayout, pose_point_jacobian

#: Frames whose covariance blocks are solved for at once (memory: T n x CHUNK n doubles).
CHUNK_FRAMES = 16


def joint_position_sigma_m(layout: PoseLayout, pca: Pca, v: np.ndarray, cov_v: np.ndarray,
                           y: np.ndarray | None = None) -> np.ndarray:
    """(T, J) the joints' world-position scales of frames with variables v (T, 4 + dx) =
    [root position, heading, states] and the variables' covariances cov_v (T, n, n); y, the
    frames' features, when they are not ``C x + D`` (the offline solver's key offsets)."""
    if y is None:
        y = pca.features_from_states(v[:, NUM_GLOBAL:])
    joints = np.arange(layout.skeleton.num_joints)
    _, jac_q = pose_point_jacobian(layout, v[:, :3], v[:, 3], y, joints,
                                   np.zeros((len(joints), 3)))
    jac_v = np.concatenate([jac_q[..., :NUM_GLOBAL], jac_q[..., NUM_GLOBAL:] @ pca.basis],
                           axis=-1)                                      # (T, J, 3, n)
    cov_p = np.einsum("tjan,tnm,tjbm->tjab", jac_v, cov_v, jac_v)
    return np.sqrt(np.trace(cov_p, axis1=-2, axis2=-1) / 3.0)


def dense_frame_covariance(normal: np.ndarray, frame: int, frame_size: int) -> np.ndarray:
    """(n, n) frame ``frame``'s block of the inverse of a dense normal matrix (F n, F n)."""
    size = len(normal)
    rows = slice(frame * frame_size, (frame + 1) * frame_size)
    select = np.zeros((size, frame_size))
    select[rows] = np.eye(frame_size)
    factor = cho_factor(normal + 1e-12 * np.eye(size), check_finite=False)
    return cho_solve(factor, select, check_finite=False)[rows]


def banded_frame_covariances(eq: NormalEquations) -> np.ndarray:
    """(T, n, n) every frame's block of the inverse of block-banded normal equations, by
    solving for the frames' unit columns, `CHUNK_FRAMES` frames at a time."""
    t, n = eq.num_frames, eq.frame_size
    factor = cholesky_banded(eq._band(0.0), lower=True)
    out = np.empty((t, n, n))
    for start in range(0, t, CHUNK_FRAMES):
        stop = min(start + CHUNK_FRAMES, t)
        cols = np.zeros((t * n, (stop - start) * n))
        cols[start * n:stop * n] = np.eye((stop - start) * n)
        solved = cho_solve_banded((factor, True), cols)
        for k in range(start, stop):
            out[k] = solved[k * n:(k + 1) * n, (k - start) * n:(k - start + 1) * n]
    return out
