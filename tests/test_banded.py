"""The block-banded normal equations against a dense least-squares solve."""

import numpy as np

from solver.banded import NormalEquations, ResidualGroups


def test_banded_solve_matches_dense():
    rng = np.random.default_rng(0)
    t, n, w = 7, 3, 2
    groups = []
    # Groups touching frames (f-2, f-1, f) with some history (-1) at the start, and a
    # single-frame group per frame so the system is well posed.
    frames = np.array([[f - 2 if f >= 2 else -1, f - 1 if f >= 1 else -1, f] for f in range(t)])
    groups.append(ResidualGroups(frames, rng.normal(size=(t, 4)),
                                 rng.normal(size=(t, 4, 3, n))))
    single = np.arange(t)[:, None]
    groups.append(ResidualGroups(single, rng.normal(size=(t, n)),
                                 rng.normal(size=(t, n, 1, n))))
    eq = NormalEquations(t, n, w)
    dense_j = np.zeros((0, t * n))
    dense_r = np.zeros(0)
    for g in groups:
        eq.add(g)
        for row in range(len(g.frames)):
            block = np.zeros((g.residuals.shape[1], t * n))
            for a, f in enumerate(g.frames[row]):
                if f >= 0:
                    block[:, f * n:(f + 1) * n] = g.jacobians[row, :, a]
            dense_j = np.vstack([dense_j, block])
            dense_r = np.concatenate([dense_r, g.residuals[row]])
    np.testing.assert_allclose(eq.cost, dense_r @ dense_r)
    np.testing.assert_allclose(eq.gradient.reshape(-1), dense_j.T @ dense_r, atol=1e-12)
    delta = eq.solve(damping=0.0)
    expected = np.linalg.lstsq(dense_j, -dense_r, rcond=None)[0]
    np.testing.assert_allclose(delta.reshape(-1), expected, atol=1e-6)
    # Marquardt damping scales the diagonal.
    h = dense_j.T @ dense_j
    damped = np.linalg.solve(h + 0.5 * np.diag(np.diag(h)), -dense_j.T @ dense_r)
    np.testing.assert_allclose(eq.solve(damping=0.5).reshape(-1), damped, atol=1e-6)


def test_shared_jacobian_gives_the_same_normal_equations():
    rng = np.random.default_rng(1)
    t, n = 6, 2
    frames = np.array([[f - 1 if f else -1, f] for f in range(t)])
    jac = np.broadcast_to(rng.normal(size=(3, 2, n)), (t, 3, 2, n)).copy()
    res = rng.normal(size=(t, 3))
    plain, shared = NormalEquations(t, n, 1), NormalEquations(t, n, 1)
    plain.add(ResidualGroups(frames, res, jac))
    shared.add(ResidualGroups(frames, res, jac, shared_jacobian=True))
    np.testing.assert_allclose(shared.blocks, plain.blocks, atol=1e-12)
    np.testing.assert_allclose(shared.gradient, plain.gradient, atol=1e-12)
