"""Posterior uncertainty (issue 17): the Gauss-Newton Hessian J^T J of the calibrated
objective at the solution is the inverse posterior covariance of the frame variables
(Laplace's approximation: the objective is a negative log-density of whitened residuals). A
frame's covariance is its block of the inverse; a joint's world-position covariance is that
block carried through the joint's Jacobian; its scale ``sigma_m`` is the square root of the
mean of the covariance's three diagonal entries (m).

Used by the live solver (`solver.horizon.RecedingHorizon.joint_sigma_m`, on its window's dense
normal matrix) and the offline one (`solver.synthesis.joint_sigma_m`, on the block-banded one).

**A take's style.** The densities treat frames as independent draws about the training mean,
but a performer holds an own mean pose for the whole take: an offset ``s ~ N(0, S)`` of every
frame's state (S, `Calibration.style_covariance`, learned from the training clips' means).
The estimate is not moved by it, but it is biased by it where the prior decides the pose: the
linearised estimate solves ``N x = H_data d + H_hist m + H_prior mu``, so its bias is ``G s``
with (`style_bias`)::

    G = N^-1 (H_data E + H_hist (E + B_hist)) - E

E puts s on every frame's states, H_data is the markers' (or the constraints') part of the
normal matrix N, H_hist the history's prior (live) and B_hist its own bias per unit of s: the
rows of G of the frames that joined the history (a take's padding frames before the first:
``-E``, as biased as the prior). The posterior covariance of a frame's variables is then
``P + G S G^T`` (`with_style`): where markers fix the pose, G is zero; where only the prior
sees it, the style's spread is added. Coverage on held-out performers: BENCHMARKS.md, issue 17,
session 14.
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


def state_offset_map(num_frames: int, frame_size: int, num_states: int) -> np.ndarray:
    """(F n, dx) E: one state offset on every frame's states (the last ``num_states`` of each
    frame's ``frame_size`` variables), nothing on the roots."""
    out = np.zeros((num_frames, frame_size, num_states))
    out[:, NUM_GLOBAL:] = np.eye(num_states)
    return out.reshape(num_frames * frame_size, num_states)


def style_bias(solve, data_times_offset: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """(F n, dx) G = N^-1 (data_times_offset) - E (module docstring), ``solve`` applying
    N^-1 to columns, ``data_times_offset`` the right-hand side (H_data E, plus the history's
    term live), ``offset`` E (`state_offset_map`)."""
    return solve(data_times_offset) - offset


def with_style(cov_v: np.ndarray, bias: np.ndarray, style_covariance: np.ndarray | None
               ) -> np.ndarray:
    """(..., n, n) the frames' covariances plus the style's ``G S G^T`` (bias (..., n, dx));
    unchanged when the model has no style covariance."""
    if style_covariance is None:
        return cov_v
    return cov_v + bias @ style_covariance @ np.swapaxes(bias, -1, -2)


def dense_frame_covariance(normal: np.ndarray, frame: int, frame_size: int) -> np.ndarray:
    """(n, n) frame ``frame``'s block of the inverse of a dense normal matrix (F n, F n)."""
    size = len(normal)
    rows = slice(frame * frame_size, (frame + 1) * frame_size)
    select = np.zeros((size, frame_size))
    select[rows] = np.eye(frame_size)
    factor = cho_factor(normal + 1e-12 * np.eye(size), check_finite=False)
    return cho_solve(factor, select, check_finite=False)[rows]


def banded_factor(eq: NormalEquations) -> np.ndarray:
    """The banded Cholesky factor of the normal equations, for `banded_frame_covariances`
    and `banded_style_bias`."""
    return cholesky_banded(eq._band(0.0), lower=True)


def banded_frame_covariances(eq: NormalEquations, factor: np.ndarray | None = None
                             ) -> np.ndarray:
    """(T, n, n) every frame's block of the inverse of block-banded normal equations, by
    solving for the frames' unit columns, `CHUNK_FRAMES` frames at a time (``factor``:
    `banded_factor`'s, when it is at hand)."""
    factor = banded_factor(eq) if factor is None else factor
    return _banded_blocks(factor, eq.num_frames, eq.frame_size)


def banded_style_bias(eq: NormalEquations, data: NormalEquations, num_states: int,
                      factor: np.ndarray | None = None) -> np.ndarray:
    """(T, n, dx) every frame's bias per unit of a style offset (`style_bias`; offline there
    is no history), ``data`` the constraints' part of ``eq`` (``factor`` as in
    `banded_frame_covariances`)."""
    t, n = eq.num_frames, eq.frame_size
    factor = banded_factor(eq) if factor is None else factor
    offset = state_offset_map(t, n, num_states)
    bias = style_bias(lambda rhs: cho_solve_banded((factor, True), rhs),
                      data.times(offset.reshape(t, n, -1)).reshape(t * n, -1), offset)
    return bias.reshape(t, n, num_states)


def _banded_blocks(factor: np.ndarray, t: int, n: int) -> np.ndarray:
    """(T, n, n) the diagonal blocks of the inverse of the factorised banded matrix."""
    out = np.empty((t, n, n))
    for start in range(0, t, CHUNK_FRAMES):
        stop = min(start + CHUNK_FRAMES, t)
        cols = np.zeros((t * n, (stop - start) * n))
        cols[start * n:stop * n] = np.eye((stop - start) * n)
        solved = cho_solve_banded((factor, True), cols)
        for k in range(start, stop):
            out[k] = solved[k * n:(k + 1) * n, (k - start) * n:(k - start + 1) * n]
    return out
