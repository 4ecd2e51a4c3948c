"""Gaussian priors from marginalisation (the live solver's committed history, `solver.horizon`).

A quadratic model of an objective (twice a negative log-density) about a point ``u0``,
``c + 2 g^T d + d^T H d`` with ``d = u - u0``, is a Gaussian in u. Leaving some variables out
of a problem while keeping what the terms on them said about the others is the marginal of
that Gaussian: the Schur complement of the dropped variables' block of H (Sibley, Matthies &
Sukhatme 2010, "Sliding window filter"; in moving-horizon estimation, the arrival cost). Its
residual form ``R (u - mean)``, with ``R^T R`` the kept variables' information, adds to a
least-squares problem as one more block of whitened residuals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cholesky, solve_triangular


@dataclass(frozen=True, eq=False)
class GaussianPrior:
    """N(mean, (R^T R)^-1) over d variables as the residual ``R (u - mean)``: R (d, d) upper
    triangular (the square root of the information ``R^T R``), mean (d,)."""

    sqrt_information: np.ndarray
    mean: np.ndarray
    information: np.ndarray

    def residuals(self, u: np.ndarray) -> np.ndarray:
        return self.sqrt_information @ (np.ravel(u) - self.mean)

    @classmethod
    def of_information(cls, information: np.ndarray, mean: np.ndarray) -> "GaussianPrior":
        return cls(cholesky(information, lower=False, check_finite=False),
                   np.ravel(mean).astype(float), np.asarray(information, dtype=float))


def marginalised(normal: np.ndarray, gradient: np.ndarray, u0: np.ndarray, drop: int
                 ) -> GaussianPrior:
    """The Gaussian over all but the first ``drop`` variables of the quadratic ``2 g^T d +
    d^T H d`` about u0 (d,) (H = ``normal`` (d, d) positive definite, g = ``gradient``): the
    dropped variables integrated out. Its information is the Schur complement
    ``H_bb - H_ba H_aa^-1 H_ab``; its mean is where the quadratic, minimised over the dropped
    variables, is least. One Cholesky factorisation ``H = U^T U`` (U upper, the dropped
    variables first) gives both: the Schur complement is ``U_bb^T U_bb``, and
    ``U_ab^T U_aa^-T g_a`` is the part of g the dropped variables absorb."""
    factor = cholesky(normal, lower=False, check_finite=False)
    a, b = slice(0, drop), slice(drop, len(normal))
    upper = factor[b, b]
    absorbed = factor[a, b].T @ solve_triangular(factor[a, a], gradient[a], trans="T",
                                                 check_finite=False)
    g = gradient[b] - absorbed
    step = solve_triangular(upper, solve_triangular(upper, g, trans="T", check_finite=False),
                            check_finite=False)
    return GaussianPrior(upper, np.ravel(u0)[b] - step, upper.T @ upper)
