"""Cubic B-spline unknowns: the basis, its Jacobian mapping, and a solve through it."""

import numpy as np

from solver.banded import NormalEquations, ResidualGroups
from solver.spline import spline_basis


def test_basis_is_a_partition_of_unity_and_reproduces_lines():
    basis = spline_basis(31, 4)
    np.testing.assert_allclose(basis.weights.sum(axis=1), 1.0)
    assert basis.count == 30 // 4 + 4
    # Control points on a line give the line (cubic B-splines reproduce linear functions).
    knots = np.arange(basis.count) - 1.0                 # control point j sits at knot j - 1
    controls = np.stack([2.0 * knots * 4 + 1.0, -knots], axis=1)
    frames = basis.frames(controls)
    t = np.arange(31) / 4
    np.testing.assert_allclose(frames, np.stack([2.0 * t * 4 + 1.0, -t], axis=1), atol=1e-12)
    # Fitting a spline-representable signal recovers it exactly.
    np.testing.assert_allclose(basis.frames(basis.fit(frames)), frames, atol=1e-10)


def test_groups_chain_the_jacobian_through_the_basis():
    rng = np.random.default_rng(0)
    basis = spline_basis(20, 3)
    n = 2
    frames = np.array([[f - 1 if f else -1, f] for f in range(20)])
    groups = ResidualGroups(frames, rng.normal(size=(20, 3)), rng.normal(size=(20, 3, 2, n)))
    mapped = basis.groups(groups)
    dense = basis.matrix()                               # (T, K)
    for g in range(20):
        expected = np.zeros((3, basis.count, n))
        for a, f in enumerate(frames[g]):
            if f >= 0:
                expected += groups.jacobians[g, :, a, None, :] * dense[f][None, :, None]
        got = np.zeros_like(expected)
        for c, control in enumerate(mapped.frames[g]):
            if control >= 0:
                got[:, control] += mapped.jacobians[g, :, c]
        np.testing.assert_allclose(got, expected, atol=1e-12)
    eq = NormalEquations(basis.count, n, basis.bandwidth(1))
    eq.add(mapped)                                       # fits in the stated bandwidth
