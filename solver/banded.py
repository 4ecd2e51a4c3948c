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
from functools import lru_cache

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
        # J^T r per touched frame
        jtr = np.einsum("grkn,gr->gkn", jac, r)
        for a in range(k):
            ok = valid[:, a]
            np.add.at(self.gradient, frames[ok, a], jtr[ok, a])
        for a in range(k):
            for b in range(k):
                ok = valid[:, a] & valid[:, b]
                lag = frames[:, a] - frames[:, b]          # block (row frame a, col frame b)
                ok &= lag >= 0
                if not np.any(ok):
                    continue
                if np.any(lag[ok] > self.bandwidth):
                    raise ValueError("a residual group spans more frames than the bandwidth")
                block = np.einsum("grn,grm->gnm", jac[ok, :, a], jac[ok, :, b])
                np.add.at(self.blocks, (frames[ok, b], lag[ok]), block)

    def solve(self, damping: float) -> np.ndarray:
        """Solve ``(J^T J + damping * diag(J^T J) + eps I) delta = -J^T r`` (Marquardt's
        scaling). Returns delta (T, n)."""
        t, n, w = self.num_frames, self.frame_size, self.bandwidth
        src, dst, rows = _band_layout(t, n, w)
        band = np.zeros((rows, t * n))
        band.flat[dst] = self.blocks.reshape(-1)[src]
        diag = band[0].copy()
        band[0] += damping * diag + 1e-9 * (1.0 + np.max(diag, initial=0.0))
        factor = cholesky_banded(band, lower=True)
        return cho_solve_banded((factor, True), -self.gradient.reshape(-1)).reshape(t, n)


@lru_cache(maxsize=16)
def _band_layout(t: int, n: int, w: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Where each entry of ``blocks`` (T, w+1, n, n) goes in LAPACK's lower band storage
    ``band[i - j, j] = A[i, j]``, with ``A[(s+k) n + a, s n + b] = blocks[s, k, a, b]``.
    Returns flat source indices, flat destination indices and the number of band rows."""
    s, k, a, b = np.meshgrid(np.arange(t), np.arange(w + 1), np.arange(n), np.arange(n),
                             indexing="ij")
    keep = (s + k < t) & ((k > 0) | (a >= b))
    row = (s + k) * n + a
    col = s * n + b
    diag = row - col
    rows = (w + 1) * n
    src = np.ravel_multi_index((s[keep], k[keep], a[keep], b[keep]), (t, w + 1, n, n))
    dst = np.ravel_multi_index((diag[keep], col[keep]), (rows, t * n))
    return src, dst, rows
