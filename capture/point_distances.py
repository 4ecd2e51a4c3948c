"""Distances between small 3D point sets, the labeller's and the rest-pose fit's inner loop:
all pairs' squared distances, and the nearest of a fixed set to many points."""

from __future__ import annotations

import numpy as np

__all__ = ["squared_distances", "nearest_of"]


def squared_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., N, K) squared distances of points a (..., N, 3) to points b (K, 3). Summed
    coordinate by coordinate in place (in the order ``np.sum`` takes, so the same numbers): a
    reduction over a last axis of three, and fresh temporaries, are several times slower."""
    d = a[..., :, None, 0] - b[:, 0]
    out = d * d
    for c in (1, 2):
        np.subtract(a[..., :, None, c], b[:, c], out=d)
        d *= d
        out += d
    return out


def nearest_of(b: np.ndarray):
    """A function of points a (..., N, 3) giving, for each, the nearest of points b (K, 3),
    (..., N) int, and the squared distance to it, (..., N). The nearest by ``|q|² - 2 p . q``
    (|p|² is the same for every candidate q), one matrix product about b's centre instead of
    every difference; it differs from `squared_distances`' argmin only between candidates
    within about 1e-15 m² of each other. The distance then as `squared_distances` computes
    it, the same number. What depends on b alone is computed once."""
    centre = b.mean(axis=0)
    q = b - centre
    q_t = np.ascontiguousarray(q.T)
    q_norm2 = np.sum(q * q, axis=1)

    def nearest(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        score = (a - centre) @ q_t                                      # (..., N, K)
        score *= -2.0
        score += q_norm2
        index = np.argmin(score, axis=-1)
        d = a - b[index]
        d2 = d[..., 0] * d[..., 0]
        for c in (1, 2):
            d2 += d[..., c] * d[..., c]
        return index, d2

    return nearest
