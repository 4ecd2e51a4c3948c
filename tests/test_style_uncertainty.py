"""A take's style in the posterior uncertainty (`solver.posterior`): the covariance of the
training clips' mean states, the bias map G it goes through, and what it does to the joints'
scales live and offline."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import cho_solve_banded, cholesky_banded

from conftest import MODEL, six_marker_take
from solver.banded import NormalEquations
from solver.calibration import take_style_covariance
from solver.constraints import ConstraintSet, PointPosition
from solver.horizon import HorizonSettings, RecedingHorizon
from solver.model_file import load_model, model_arrays, save_model
from solver.objective import majoriser_at
from solver.posterior import banded_style_bias
from solver.synthesis import (PRIOR_TERMS, SolverSettings, build_setup, minimise,
                              residual_groups)


@pytest.fixture(scope="module")
def model():
    return load_model(MODEL)


def test_the_style_covariance_is_the_frame_weighted_spread_of_the_clips_means():
    rng = np.random.default_rng(3)
    clips = [rng.normal(loc, 1.0, (frames, 2))
             for loc, frames in (((0.0, 1.0), 10), ((2.0, -1.0), 30), ((1.0, 0.0), 20))]
    means = np.array([c.mean(axis=0) for c in clips])
    expected = np.cov(means.T, aweights=[10, 30, 20], bias=True)
    np.testing.assert_allclose(take_style_covariance(clips), expected, atol=1e-12)
    np.testing.assert_equal(take_style_covariance(clips[:1]), np.zeros((2, 2)))


def test_the_default_model_has_one_and_a_model_file_keeps_it(model, tmp_path):
    style = model.calibration.style_covariance
    assert style.shape == (model.num_states,) * 2
    assert np.linalg.eigvalsh(style).min() > -1e-12 and np.trace(style) > 0
    save_model(tmp_path / "m.npz", model)
    np.testing.assert_array_equal(load_model(tmp_path / "m.npz").calibration.style_covariance,
                                  style)
    arrays = model_arrays(model)
    del arrays["calibration_style_covariance"]          # a file written before it existed
    np.savez(tmp_path / "old.npz", **arrays)
    assert load_model(tmp_path / "old.npz").calibration.style_covariance is None


def test_a_model_file_with_a_style_covariance_that_is_not_one_is_refused(model, tmp_path):
    from solver.errors import InputError

    arrays = model_arrays(model)
    bad = arrays["calibration_style_covariance"].copy()
    bad[0, 1] += 1.0                                      # not symmetric
    np.savez(tmp_path / "bad.npz", **{**arrays, "calibration_style_covariance": bad})
    with pytest.raises(InputError, match="calibration_style_covariance"):
        load_model(tmp_path / "bad.npz")


def test_banded_times_is_the_dense_product():
    rng = np.random.default_rng(0)
    t, n, w = 7, 3, 2
    eq = NormalEquations(t, n, w)
    eq.blocks = rng.normal(size=eq.blocks.shape)
    eq.blocks[:, 0] = eq.blocks[:, 0] + np.swapaxes(eq.blocks[:, 0], 1, 2)
    dense = np.zeros((t * n, t * n))
    for s in range(t):
        for k in range(w + 1):
            if s + k < t:
                block = eq.blocks[s, k]
                dense[(s + k) * n:(s + k + 1) * n, s * n:(s + 1) * n] = block
                dense[s * n:(s + 1) * n, (s + k) * n:(s + k + 1) * n] = block.T
    x = rng.normal(size=(t, n, 4))
    np.testing.assert_allclose(eq.times(x).reshape(t * n, 4), dense @ x.reshape(t * n, 4),
                               atol=1e-12)


def test_the_bias_map_is_the_estimates_response_to_data_moved_by_an_offset(model):
    """Offline, six joint tracks of the bundled take, at a solve's estimate v: move the tracks
    as an offset eps s of every frame's states would move them, and the Gauss-Newton step from
    v moves by eps (G + E) s (`solver.posterior`: the data follow the offset, the prior does
    not). G is neither zero (the estimate would follow the offset) nor -E (it would ignore the
    data)."""
    from solver.kinematics import forward_kinematics
    from solver.synthesis import motion_from_variables

    truth, _, joints, _ = six_marker_take(30)

    def tracks(positions):
        return ConstraintSet(truth.num_frames, truth.fps, positions=tuple(
            PointPosition(int(j), np.zeros(3), np.arange(truth.num_frames), positions[:, j])
            for j in joints))

    def joint_positions(setup, v):
        motion = motion_from_variables(setup, v)
        return forward_kinematics(motion.skeleton.parents, motion.rot_local,
                                  motion.pos_local_m)[1]

    _, pos = forward_kinematics(truth.skeleton.parents, truth.rot_local, truth.pos_local_m)
    settings = SolverSettings(max_iterations=10)
    setup, v0 = build_setup(model, truth.skeleton, tracks(pos), settings.prior)
    v = minimise(setup, v0, settings)[0]

    def normal_equations(setup, prior: bool = True):
        eq = NormalEquations(setup.num_frames, setup.frame_size, setup.bandwidth)
        for name, g in residual_groups(setup, v, majoriser_at(setup, v)):
            if prior or name not in PRIOR_TERMS:
                eq.add(g)
        return eq

    s = np.random.default_rng(1).normal(size=model.num_states) * np.sqrt(
        model.pca.variances[:model.num_states])
    offset = np.zeros_like(v)
    offset[:, 4:] = s
    eps = 1e-6
    moved = pos + joint_positions(setup, v + eps * offset) - joint_positions(setup, v)
    setup_moved, _ = build_setup(model, truth.skeleton, tracks(moved), settings.prior)
    eq, eq_moved = normal_equations(setup), normal_equations(setup_moved)
    factor = cholesky_banded(eq._band(0.0), lower=True)
    step = -cho_solve_banded((factor, True), (eq_moved.gradient - eq.gradient).ravel())
    response = step.reshape(v.shape) / eps
    bias = banded_style_bias(eq, normal_equations(setup, prior=False), model.num_states)
    predicted = bias @ s + offset
    # 0.6 %: the set-up's root-velocity target comes from the tracks' own start, and moves too
    assert np.linalg.norm(predicted - response) < 0.02 * np.linalg.norm(response)
    assert np.linalg.norm(response - offset) > 0.1 * np.linalg.norm(offset)
    assert np.linalg.norm(response) > 0.1 * np.linalg.norm(offset)


def test_live_the_style_widens_what_only_the_prior_sees(model):
    """Six markers on the bundled take: with the style tracked (`HorizonSettings.uncertainty`)
    every joint's scale is at least the objective's own, the unmarked joints' grow most, and
    the marked ones stay the smallest."""
    truth, _, joints, markers = six_marker_take(60)
    sigma = {}
    for tracked in (False, True):
        horizon = RecedingHorizon(model, truth.skeleton, joints, np.zeros((len(joints), 3)),
                                  truth.fps, HorizonSettings(uncertainty=tracked))
        for m in markers:
            horizon.step(m)
        sigma[tracked] = horizon.joint_sigma_m()
    unmarked = np.setdiff1d(np.arange(truth.skeleton.num_joints), joints)
    assert np.all(sigma[True] >= sigma[False] - 1e-12)
    growth = sigma[True] - sigma[False]
    assert growth[unmarked].mean() > 3 * growth[joints].mean(), growth
    assert sigma[True][joints].mean() < sigma[True][unmarked].mean()
