"""Uniform cubic B-splines over frames (paper §5.3: "we follow a standard approach of
representing x_t and u_t using cubic B-splines").

With control points every ``spacing`` frames, frame t is the blend of four consecutive control
points ``c[j(t)] .. c[j(t)+3]`` with the cubic B-spline weights of its position between knots,
so the per-frame unknowns become ``K = floor((T-1)/spacing) + 4`` control points and the
normal equations stay block-banded (in control points).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.banded import ResidualGroups


@dataclass(frozen=True, eq=False)
class SplineBasis:
    """first (T,) index of each frame's first control point; weights (T, 4); count K;
    spacing, frames between knots."""

    first: np.ndarray
    weights: np.ndarray
    count: int
    spacing: int

    def frames(self, controls: np.ndarray) -> np.ndarray:
        """Frame values (T, n) of control points (K, n)."""
        idx = self.first[:, None] + np.arange(4)
        return np.einsum("ti,tin->tn", self.weights, controls[idx])

    def matrix(self) -> np.ndarray:
        """The dense (T, K) blending matrix (for fitting control points)."""
        out = np.zeros((len(self.first), self.count))
        np.put_along_axis(out, self.first[:, None] + np.arange(4), self.weights, axis=1)
        return out

    def fit(self, values: np.ndarray) -> np.ndarray:
        """Least-squares control points (K, n) whose spline is nearest to values (T, n)."""
        return np.linalg.lstsq(self.matrix(), values, rcond=None)[0]

    def bandwidth(self, frame_bandwidth: int) -> int:
        """Control-point bandwidth of residual groups that span frame_bandwidth + 1 frames."""
        return -(-frame_bandwidth // self.spacing) + 3

    def groups(self, groups: ResidualGroups) -> ResidualGroups:
        """The same residuals with Jacobians with respect to control points: a group touching
        frames f_a touches control points first[f_a] .. first[f_a] + 3 of each."""
        frames, jac = groups.frames, groups.jacobians
        g, r, k, n = jac.shape
        valid = frames >= 0
        starts = np.where(valid, self.first[np.maximum(frames, 0)], np.iinfo(np.int64).max)
        start = starts.min(axis=1)
        ends = np.where(valid, self.first[np.maximum(frames, 0)] + 3, -1).max(axis=1)
        width = int(max(np.max(ends - start, initial=0) + 1, 1)) if g else 1
        out = np.zeros((g, r, width, n))
        for a in range(k):
            ok = valid[:, a]
            if not np.any(ok):
                continue
            w = self.weights[frames[ok, a]]                               # (G', 4)
            offset = self.first[frames[ok, a]] - start[ok]                # (G',)
            for i in range(4):
                cols = offset + i
                out[np.flatnonzero(ok), :, cols, :] += (w[:, i, None, None]
                                                        * jac[ok, :, a, :])
        control = np.where(np.arange(width)[None] + start[:, None] < self.count,
                           np.arange(width)[None] + start[:, None], -1)
        if g == 0:
            control = np.zeros((0, width), dtype=np.int64)
        return ResidualGroups(control, groups.residuals, out)


def spline_basis(num_frames: int, spacing: int) -> SplineBasis:
    """Uniform cubic B-spline with a knot every ``spacing`` frames over 0 .. num_frames-1."""
    if spacing < 1:
        raise ValueError(f"spline spacing must be at least 1 frame, got {spacing}")
    count = (num_frames - 1) // spacing + 4
    u = np.arange(num_frames) / spacing
    first = np.minimum(np.floor(u).astype(np.int64), count - 4)
    s = u - first
    weights = np.stack([(1 - s) ** 3, 3 * s ** 3 - 6 * s ** 2 + 4,
                        -3 * s ** 3 + 3 * s ** 2 + 3 * s + 1, s ** 3], axis=1) / 6.0
    return SplineBasis(first, weights, count, spacing)
