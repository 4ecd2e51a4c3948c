"""Normal equations that are block-banded in time, and their Levenberg-Marquardt solve.

The unknowns are ``T`` frames of ``n`` variables each. Every residual group touches a few
consecutive frames (at most ``bandwidth + 1``), so ``J^T J`` is block-banded: the block of
frames (t, s) is zero for ``|t - s| > bandwidth``. It is kept as ``blocks[t, k]`` = block
(t + k, t) for k = 0..bandwidth (lower triangle) and factorised with LAPACK's banded Cholesky
(`scipy.linalg.cholesky_banded`): O(T n^3 bandwidth^2) work and O(T n^2 bandwidth) memory,
never a dense ``T n x T n`` matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve_banded, cholesky_banded


@dataclass(frozen=True, eq=False)
class ResidualGroups:
    """G residual groups of the same shape.

    frames : (G, k) int, the frames each group touches; -1 marks a frame that is fixed (not
        an unknown: history before the clip), whose Jacobian columns are ignored
    residuals : (G, r)
    jacobians : (G, r, k, n), d residuals / d variables of each touched frame
    """

    frames: np.ndarray
    residuals: np.ndarray
    jacobians: np.ndarray
    #: True when every group has the same Jacobian (a linear term with constant weights, as
    #: the dynamics with one mixture component): J^T J blocks are then formed once.
    shared_jacobian: bool = False
    #: ``(coefficients (G, K), matrices (K, k, d, k, d), columns)``: each group's J^T J is
    #: ``sum_c coefficients[g, c] matrices[c]`` on the variables ``columns`` (a slice of d)
    #: of its k frames and zero elsewhere, given when a term knows it more cheaply than its
    #: Jacobians' products (the mixture dynamics: `solver.objective.dynamics_residuals`).
    normal_mixture: tuple | None = None

    @property
    def cost(self) -> float:
        return float(np.sum(self.residuals * self.residuals))


class NormalEquations:
    """Accumulates ``J^T J`` (block-banded) and ``J^T r`` over residual groups."""

    def __init__(self, num_frames: int, frame_size: int, bandwidth: int):
        self.num_frames, self.frame_size, self.bandwidth = num_frames, frame_size, bandwidth
        self.blocks = np.zeros((num_frames, bandwidth + 1, frame_size, frame_size))
        self.gradient = np.zeros((num_frames, frame_size))
        self.cost = 0.0

    def add(self, groups: ResidualGroups) -> None:
        frames, r, jac = groups.frames, groups.residuals, groups.jacobians
        self.cost += groups.cost
        k = frames.shape[1]
        valid = frames >= 0
        jac_t = np.swapaxes(jac, 1, 2)                                   # (G, k, r, n)
        jtr = np.einsum("gkrn,gr->gkn", jac_t, r)
        for a in range(k):
            ok = valid[:, a]
            _scatter_add(self.gradient, frames[ok, a], jtr[ok, a])
        for a in range(k):
            for b in range(k):
                ok = valid[:, a] & valid[:, b]
                lag = frames[:, a] - frames[:, b]          # block (row frame a, col frame b)
                ok &= lag >= 0
                if not np.any(ok):
                    continue
                if np.any(lag[ok] > self.bandwidth):
                    raise ValueError("a residual group spans more frames than the bandwidth")
                block, columns = _normal_block(groups, jac_t, ok, a, b)
                _scatter_add(self.blocks, (frames[ok, b], lag[ok]), block, columns)

    def times(self, x: np.ndarray) -> np.ndarray:
        """``J^T J x`` for columns x (T, n, c) -> (T, n, c), from the lower blocks and their
        transposes (the matrix is symmetric)."""
        t = self.num_frames
        out = np.einsum("tab,tbc->tac", self.blocks[:, 0], x)
        for k in range(1, min(self.bandwidth, t - 1) + 1):
            lower = self.blocks[:t - k, k]                     # block (s + k, s)
            out[k:] += np.einsum("tab,tbc->tac", lower, x[:t - k])
            out[:t - k] += np.einsum("tba,tbc->tac", lower, x[k:])
        return out

    def solve(self, damping: float) -> np.ndarray:
        """Solve ``(J^T J + damping * diag(J^T J) + eps I) delta = -J^T r`` (Marquardt's
        scaling). Returns delta (T, n)."""
        factor = cholesky_banded(self._band(damping), lower=True)
        return cho_solve_banded((factor, True), -self.gradient.reshape(-1)).reshape(
            self.num_frames, self.frame_size)

    def _band(self, damping: float) -> np.ndarray:
        """LAPACK lower band storage ``band[i - j, j] = A[i, j]``. Column ``j = s n + b`` of
        A below the diagonal is column b of frame s's block panel
        ``[blocks[s, 0]; blocks[s, 1]; ...]`` from row b down."""
        t, n, w = self.num_frames, self.frame_size, self.bandwidth
        rows = (w + 1) * n
        panel = np.zeros((t, rows + n, n))
        panel[:, :rows] = self.blocks.reshape(t, rows, n)
        band = np.empty((rows, t * n))
        for b in range(n):
            band[:, b::n] = panel[:, b:b + rows, b].T
        diag = band[0].copy()
        band[0] += damping * diag + 1e-9 * (1.0 + np.max(diag, initial=0.0))
        return band


def _normal_block(groups: ResidualGroups, jac_t: np.ndarray, ok: np.ndarray, a: int, b: int
                  ) -> tuple[np.ndarray, slice | None]:
    """The block (row frame a, column frame b) of J^T J of the groups selected by ``ok``
    (G', n, n), or (G', d, d) on the frame variables it returns (None: all of them)."""
    if groups.shared_jacobian:
        first = np.flatnonzero(ok)[0]
        size = jac_t.shape[3]
        return np.broadcast_to(jac_t[first, a].T @ jac_t[first, b],
                               (int(ok.sum()), size, size)), None
    if groups.normal_mixture is not None:
        coefficients, matrices, columns = groups.normal_mixture
        num, d = len(matrices), matrices.shape[2]
        small = coefficients[ok] @ np.ascontiguousarray(matrices[:, a, :, b, :]).reshape(
            num, d * d)
        return small.reshape(-1, d, d), columns
    return np.swapaxes(jac_t[ok, a], 1, 2) @ jac_t[ok, b], None


def _scatter_add(target: np.ndarray, index, values: np.ndarray,
                 columns: slice | None = None) -> None:
    """``target[index] += values`` that also sums repeated indices (fast when there are
    none, the usual case: one group per frame); with ``columns``, into the sub-block
    ``target[index][..., columns, columns]`` only."""
    tail = () if columns is None else (columns, columns)
    if isinstance(index, tuple) and len(index) == 2 and len(index[0]) > 1 and \
            np.all(np.diff(index[0]) == 1) and np.all(index[1] == index[1][0]):
        # frames in a run at one lag (a term on every frame): a view, not a gather-scatter
        target[(slice(index[0][0], index[0][-1] + 1), int(index[1][0]), *tail)] += values
        return
    flat = np.ravel_multi_index(index, target.shape[:len(index)]) if isinstance(index, tuple) \
        else np.asarray(index)
    at = index if columns is None else (*index, *tail)
    if len(np.unique(flat)) == len(flat):
        target[at] += values
    else:
        np.add.at(target, at, values)
