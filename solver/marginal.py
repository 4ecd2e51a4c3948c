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


@dataclass(frozen=True, eq=False)
class Elimination:
    """The quadratic ``2 g^T d + d^T H d`` (d = u - u0) with its first variables eliminated,
    i.e. minimised over for every value of the rest (`eliminated`): the rest's Schur
    complement ``normal`` and absorbed ``gradient``, the same quadratic in the rest alone, and
    what gives the eliminated variables' step back from the rest's (`dropped_step`)."""

    normal: np.ndarray
    gradient: np.ndarray
    upper_dropped: np.ndarray               # U_aa, H_aa = U_aa^T U_aa
    upper_cross: np.ndarray                 # U_ab = U_aa^-T H_ab
    white_gradient: np.ndarray              # U_aa^-T g_a

    def dropped_step(self, kept_step: np.ndarray) -> np.ndarray:
        """The eliminated variables' step that minimises the quadratic given the rest's:
        ``-H_aa^-1 (g_a + H_ab d_b) = -U_aa^-1 (U_aa^-T g_a + U_ab d_b)``."""
        if not len(self.upper_dropped):
            return np.zeros(0)
        return -solve_triangular(self.upper_dropped,
                                 self.white_gradient + self.upper_cross @ kept_step,
                                 check_finite=False)


def eliminated(normal: np.ndarray, gradient: np.ndarray, drop: int) -> Elimination:
    """The first ``drop`` variables of ``2 g^T d + d^T H d`` (H = ``normal`` (d, d), its
    first block H_aa positive definite; g = ``gradient``) eliminated: the Schur complement
    ``H_bb - H_ba H_aa^-1 H_ab = H_bb - U_ab^T U_ab`` and the gradient less the part the
    dropped variables absorb, ``U_ab^T U_aa^-T g_a``, from one Cholesky factorisation of
    H_aa. H_bb need not be definite (the markers, added later, may make it so)."""
    a, b = slice(0, drop), slice(drop, len(normal))
    if drop == 0:
        empty = np.zeros((0, len(normal)))
        return Elimination(normal, gradient, np.zeros((0, 0)), empty, np.zeros(0))
    upper = cholesky(normal[a, a], lower=False, check_finite=False)
    cross = solve_triangular(upper, normal[a, b], trans="T", check_finite=False)
    white = solve_triangular(upper, gradient[a], trans="T", check_finite=False)
    return Elimination(normal[b, b] - cross.T @ cross, gradient[b] - cross.T @ white, upper,
                       cross, white)


def marginalised(normal: np.ndarray, gradient: np.ndarray, u0: np.ndarray, drop: int
                 ) -> GaussianPrior:
    """The Gaussian over all but the first ``drop`` variables of the quadratic ``2 g^T d +
    d^T H d`` about u0 (d,), H positive definite (`eliminated`): the dropped variables
    integrated out. Its information is the Schur complement; its mean is where the
    quadratic, minimised over the dropped variables, is least."""
    e = eliminated(normal, gradient, drop)
    upper = cholesky(e.normal, lower=False, check_finite=False)
    step = solve_triangular(upper, solve_triangular(upper, e.gradient, trans="T",
                                                    check_finite=False), check_finite=False)
    return GaussianPrior(upper, np.ravel(u0)[drop:] - step, e.normal)
