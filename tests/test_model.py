"""The statistical dynamic model on data whose true system is known, its priors, and the
model file."""

import json

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from solver.errors import InputError
from solver.gmm import GaussianMixture, fit_gaussian_mixture
from solver.model import (RIDGE_TARGETS, TRAINING_STAGES, TrainingSettings,
                          control_basis_from_residuals, fit_pca, fit_transition,
                          ridge_target_transition, train_model)
from solver.model_file import FORMAT_VERSION, load_model, model_arrays, save_model
from solver.pose import features_from_motion, layout_from_motions
from solver.reconstruction import control_projectors, reconstruct_states
from synthetic import random_motion

RNG = np.random.default_rng(5)


def simulate(transition, basis, frames, clips, noise=0.0):
    """Clips from x_n = sum_i A_i x_{n-i} + B u_n with unit Gaussian controls."""
    m, dx, _ = transition.shape
    out = []
    for _ in range(clips):
        x = np.zeros((frames, dx))
        x[:m] = RNG.normal(size=(m, dx))
        for n in range(m, frames):
            x[n] = sum(transition[i - 1] @ x[n - i] for i in range(1, m + 1))
            x[n] += basis @ RNG.normal(size=basis.shape[1]) + noise * RNG.normal(size=dx)
        out.append(x)
    return out


def stable_system(dx=6, du=2):
    a1 = 0.5 * np.eye(dx) + 0.05 * RNG.normal(size=(dx, dx))
    a2 = 0.3 * np.eye(dx) + 0.05 * RNG.normal(size=(dx, dx))
    basis, _ = np.linalg.qr(RNG.normal(size=(dx, du)))
    return np.stack([a1, a2]), basis


def test_least_squares_recovers_the_true_system():
    # Controls excite every direction of x, so A is identifiable; the standard error of each
    # coefficient is about 1/sqrt(frames) ~ 0.007.
    transition, basis = stable_system(dx=6, du=6)
    clips = simulate(transition, basis, 500, 40)
    # The fit centres each clip; centring a stationary zero-mean process barely moves A.
    fitted, residuals = fit_transition(clips, order=2)
    np.testing.assert_allclose(fitted, transition, atol=0.03)
    assert residuals.shape == (40 * 498, 6)


@pytest.mark.parametrize("target", RIDGE_TARGETS)
def test_ridge_pulls_the_fit_to_its_target(target):
    transition, basis = stable_system(dx=6, du=6)
    clips = simulate(transition, basis, 200, 5)
    goal = ridge_target_transition(target, 2, 6)
    free = np.abs(fit_transition(clips, order=2)[0] - goal).max()
    pulled = np.abs(fit_transition(clips, order=2, ridge=1e6, ridge_target=target)[0] - goal).max()
    assert free > 0.1 and pulled < 1e-3 * free


def test_random_walk_target_keeps_the_pose():
    goal = ridge_target_transition("random-walk", 3, 4)
    np.testing.assert_array_equal(goal[0], np.eye(4))
    assert not np.any(goal[1:])
    with pytest.raises(ValueError, match="ridge-target"):
        TrainingSettings(ridge_target="zero")


def test_control_basis_is_the_span_of_the_residuals():
    _, basis = stable_system(dx=6, du=2)
    residuals = RNG.normal(size=(5000, 2)) @ basis.T + 0.01 * RNG.normal(size=(5000, 6))
    w, s, du = control_basis_from_residuals(residuals, None, control_energy=0.99)
    assert du == 2
    # span(W[:, :2]) == span(B): the projectors agree.
    np.testing.assert_allclose(w[:, :2] @ w[:, :2].T, basis @ basis.T, atol=0.01)
    assert s[2] < 0.05 * s[1]
    assert control_basis_from_residuals(residuals, 4, 0.99)[2] == 4


def test_pca_dimension_by_variance():
    data = RNG.normal(size=(1000, 5)) * [10.0, 5.0, 1.0, 0.01, 0.01]
    assert fit_pca(data, None, 0.99).basis.shape == (5, 2)   # 125 of 126
    assert fit_pca(data, None, 0.995).basis.shape == (5, 3)
    assert fit_pca(data, 2, 0.99).basis.shape == (5, 2)
    pca = fit_pca(data, None, 1.0)
    np.testing.assert_allclose(pca.features_from_states(pca.states_from_features(data)), data,
                               atol=1e-9)


def test_reconstruction_exact_with_all_controls_and_one_step_without():
    transition, basis = stable_system()
    x = simulate(transition, basis, 100, 1)[0]
    w, _, _ = control_basis_from_residuals(fit_transition([x], 2)[1], None, 0.9)
    recon = reconstruct_states(transition, control_projectors(w, np.array([0, 2, 6])), x)
    np.testing.assert_allclose(recon[2], x, atol=1e-12)
    # du = 0: each frame is the free system's step from the true history,
    # xhat_n = A1 x_{n-1} + A2 x_{n-2}; the first m frames are given.
    np.testing.assert_array_equal(recon[0, :2], x[:2])
    for n in range(2, 100):
        np.testing.assert_allclose(recon[0, n], transition[0] @ x[n - 1] + transition[1] @ x[n - 2],
                                   atol=1e-12)
    # du = 2: the innovation's part in span(W[:, :2]) is restored.
    z = x[50] - recon[0, 50]
    np.testing.assert_allclose(recon[1, 50], recon[0, 50] + w[:, :2] @ (w[:, :2].T @ z),
                               atol=1e-12)


def test_gmm_density_matches_scipy():
    gmm = GaussianMixture(np.array([0.3, 0.7]), np.array([[0.0, 1.0], [2.0, -1.0]]),
                          np.array([[[1.0, 0.2], [0.2, 0.5]], [[0.3, 0.0], [0.0, 2.0]]]))
    v = RNG.normal(size=(20, 2))
    expected = np.log(0.3 * multivariate_normal([0, 1], gmm.covariances[0]).pdf(v)
                      + 0.7 * multivariate_normal([2, -1], gmm.covariances[1]).pdf(v))
    np.testing.assert_allclose(gmm.log_density(v), expected, rtol=1e-10)
    np.testing.assert_allclose(gmm.responsibilities(v).sum(axis=-1), 1.0)


def test_gmm_fit_finds_separated_clusters():
    data = np.concatenate([RNG.normal(size=(300, 2)) * 0.1 + [5, 0],
                           RNG.normal(size=(600, 2)) * 0.1 - [5, 0]])
    gmm = fit_gaussian_mixture(data, 2)
    order = np.argsort(gmm.means[:, 0])
    np.testing.assert_allclose(gmm.means[order], [[-5, 0], [5, 0]], atol=0.05)
    np.testing.assert_allclose(gmm.weights[order], [2 / 3, 1 / 3], atol=0.01)


def small_model(components=2):
    motions = [random_motion(frames=120)[0] for _ in range(3)]
    # Same skeleton for all three clips.
    motions = [type(m)(motions[0].skeleton, m.rot_local, m.pos_local_m, m.fps) for m in motions]
    layout = layout_from_motions(motions)
    feats = [features_from_motion(layout, m).y for m in motions]
    settings = TrainingSettings(order=2, num_components=components, num_controls=2)
    stages = []
    model = train_model(layout, feats, settings, {"files": ["a", "b", "c"]}, stages.append)
    assert stages == list(TRAINING_STAGES), "every training stage is reported, in order"
    return model


def test_model_file_round_trip(tmp_path):
    model = small_model()
    path = tmp_path / "m.npz"
    save_model(path, model)
    with np.load(path, allow_pickle=False) as npz:        # no pickled object inside
        assert str(npz["format"]) == "pantomap-model"
        meta = json.loads(str(npz["metadata"]))
    assert meta["order"] == 2 and meta["num_controls"] == 2
    assert meta["joint_names"] == list(model.layout.skeleton.names)
    back = load_model(path)
    for key, value in model_arrays(model).items():
        if key != "metadata":
            np.testing.assert_array_equal(model_arrays(back)[key], value)


def test_bad_model_files_are_one_clear_error(tmp_path):
    model = small_model(components=1)
    good = tmp_path / "good.npz"
    save_model(good, model)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:200])
    wrong_version = tmp_path / "v99.npz"
    arrays = model_arrays(model)
    arrays["version"] = np.array(FORMAT_VERSION + 98)
    np.savez(wrong_version, **arrays)
    bad_shape = tmp_path / "shape.npz"
    arrays = model_arrays(model)
    arrays["pca_mean"] = arrays["pca_mean"][:-1]
    np.savez(bad_shape, **arrays)
    pickled = tmp_path / "pickled.npz"
    arrays = model_arrays(model)
    arrays["metadata"] = np.array([{"evil": 1}], dtype=object)
    np.savez(pickled, **arrays)
    for path, words in [(tmp_path / "missing.npz", "no such model file"),
                        (truncated, "not a readable model file"),
                        (wrong_version, f"format version {FORMAT_VERSION + 98}"),
                        (bad_shape, "inconsistent shapes"),
                        (pickled, "model file")]:
        with pytest.raises(InputError) as info:
            load_model(path)
        assert str(path) in str(info.value)
        assert words in str(info.value)


def test_stabilised_transition_scales_every_mode():
    from solver.model import companion_matrix, spectral_radius, stabilised_transition
    rng = np.random.default_rng(3)
    transition = 0.6 * rng.standard_normal((3, 4, 4))
    radius = spectral_radius(transition)
    assert radius > 1.0
    stable = stabilised_transition(transition, 0.95)
    np.testing.assert_allclose(spectral_radius(stable), 0.95)
    before = np.sort_complex(np.linalg.eigvals(companion_matrix(transition)))
    after = np.sort_complex(np.linalg.eigvals(companion_matrix(stable)))
    np.testing.assert_allclose(after, before * 0.95 / radius, atol=1e-9)
    calm = stabilised_transition(stable, 1.0)
    np.testing.assert_array_equal(calm, stable)


def test_a_mixtures_moments_are_its_mean_and_total_covariance():
    gmm = GaussianMixture(np.array([0.25, 0.75]), np.array([[0.0], [4.0]]),
                          np.array([[[1.0]], [[2.0]]]))
    mean, cov = gmm.moments()
    # mean 0.25 * 0 + 0.75 * 4; variance: the components' 0.25 * 1 + 0.75 * 2, plus the
    # means' spread 0.25 * 3^2 + 0.75 * 1^2
    np.testing.assert_allclose(mean, [3.0])
    np.testing.assert_allclose(cov, [[4.75]])
