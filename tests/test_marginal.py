"""Gaussian priors by marginalisation (`solver.marginal`): the Schur complement against the
dense inverse, and the residual form against the quadratic it stands for."""

import numpy as np

from solver.marginal import GaussianPrior, eliminated, marginalised


def _problem(seed: int, size: int):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((size + 3, size))
    return a.T @ a, rng.standard_normal(size), rng.standard_normal(size)


def test_the_marginal_is_the_dense_inverses_block_and_the_minimisers_part():
    normal, gradient, u0 = _problem(0, 9)
    drop = 4
    prior = marginalised(normal, gradient, u0, drop)
    covariance = np.linalg.inv(normal)
    np.testing.assert_allclose(np.linalg.inv(prior.information), covariance[drop:, drop:],
                               rtol=1e-9, atol=1e-12)
    minimiser = u0 - np.linalg.solve(normal, gradient)       # of 2 g^T d + d^T H d
    np.testing.assert_allclose(prior.mean, minimiser[drop:], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.triu(prior.sqrt_information), prior.sqrt_information)


def test_the_residual_form_is_the_quadratic():
    normal, _, mean = _problem(1, 6)
    prior = GaussianPrior.of_information(normal, mean)
    u = np.random.default_rng(2).standard_normal(6)
    r = prior.residuals(u)
    np.testing.assert_allclose(r @ r, (u - mean) @ normal @ (u - mean))


def test_the_eliminated_system_gives_the_whole_systems_step():
    normal, gradient, _ = _problem(3, 10)
    for drop in (0, 4, 10):
        e = eliminated(normal, gradient, drop)
        kept = -np.linalg.solve(e.normal, e.gradient) if drop < 10 else np.zeros(0)
        whole = -np.linalg.solve(normal, gradient)
        np.testing.assert_allclose(np.concatenate([e.dropped_step(kept), kept]), whole,
                                   rtol=1e-9, atol=1e-12)


def test_the_kept_block_need_not_be_definite_until_more_terms_arrive():
    normal, gradient, _ = _problem(4, 8)
    normal[6:, :] = normal[:, 6:] = 0.0            # two variables no term reaches yet
    normal[:6, :6] += np.eye(6)
    e = eliminated(normal, gradient, 6)
    more = np.diag([2.0, 3.0])                     # e.g. markers on them, added later
    kept = -np.linalg.solve(e.normal + more, e.gradient)
    full = normal.copy()
    full[6:, 6:] += more
    np.testing.assert_allclose(np.concatenate([e.dropped_step(kept), kept]),
                               -np.linalg.solve(full, gradient), rtol=1e-9, atol=1e-12)
