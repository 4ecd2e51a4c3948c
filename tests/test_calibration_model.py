"""The calibrated densities (solver.calibration): each piece against a hand-computed answer."""

import numpy as np

from solver.calibration import (SHRINKAGE_GRID, TEMPERATURE_GRID, best_gaussian_score,
                                calibrate, clip_innovations, gaussian_held_out_score,
                                innovation_prior_from_controls, mixture_scores,
                                root_acceleration_sigma, tempered)
from solver.gmm import GaussianMixture
from solver.model import TrainingSettings, fit_linear_system

RNG = np.random.default_rng(17)


def test_clip_innovations_are_the_dynamics_residuals_about_the_clip_mean():
    states = RNG.normal(size=(9, 2))
    transition = np.stack([np.array([[0.5, 0.1], [0.0, 0.9]]), np.array([[0.2, 0.0],
                                                                       [0.3, -0.1]])])
    x = states - states.mean(axis=0)
    expected = [x[t] - transition[0] @ x[t - 1] - transition[1] @ x[t - 2] for t in range(2, 9)]
    np.testing.assert_allclose(clip_innovations(states, transition), expected, atol=1e-12)


def test_the_best_common_temperature_is_the_held_out_variance_ratio():
    train = RNG.normal(size=(20000, 3))
    folds = [gaussian_held_out_score(train, 2.0 * RNG.normal(size=(5000, 3)))
             for _ in range(2)]
    _, temperature = best_gaussian_score(folds)
    assert abs(temperature - 4.0) < 0.15, f"temperature {temperature}, expected 4"


def test_mixture_scores_peak_at_the_held_out_scale():
    gmm = GaussianMixture(np.ones(1), np.zeros((1, 2)), np.eye(2)[None])
    held_out = 3.0 * RNG.normal(size=(4000, 2))
    best = TEMPERATURE_GRID[int(np.argmax(mixture_scores(gmm, held_out, shrinkages=(0.0,))[0]))]
    assert 7.0 < best < 12.0, f"best temperature {best}, expected about 9"
    np.testing.assert_allclose(tempered(gmm, 9.0).covariances, 9.0 * gmm.covariances)


def test_the_papers_innovation_density_from_controls():
    basis = np.linalg.qr(RNG.normal(size=(4, 2)))[0]
    control = GaussianMixture(np.array([0.25, 0.75]), RNG.normal(size=(2, 2)),
                              np.stack([np.diag([2.0, 1.0]), np.diag([0.5, 3.0])]))
    prior = innovation_prior_from_controls(control, basis, 0.1)
    perp = np.eye(4) - basis @ basis.T
    for k in range(2):
        np.testing.assert_allclose(prior.covariances[k],
                                   basis @ control.covariances[k] @ basis.T + 0.1 * perp,
                                   atol=1e-12)
        np.testing.assert_allclose(prior.means[k], basis @ control.means[k], atol=1e-12)


def test_root_acceleration_sigma_is_the_rms_second_difference():
    t = np.arange(10, dtype=float)
    track = np.stack([0.5 * 0.002 * t * t, np.zeros(10), np.zeros(10), 0.01 * t], axis=1)
    np.testing.assert_allclose(root_acceleration_sigma([track]), [0.002, 0, 0, 0], atol=1e-12)


def _clips(noise_by_subject, frames=300):
    """Order-1 dynamics x_t = 0.9 x_{t-1} + e, e ~ N(0, noise^2 I), per subject."""
    clips, subjects = [], []
    for subject, noise in noise_by_subject.items():
        for _ in range(2):
            x = np.zeros((frames, 3))
            for t in range(1, frames):
                x[t] = 0.9 * x[t - 1] + noise * RNG.normal(size=3)
            clips.append(x)                                   # features = states
            subjects.append(subject)
    return clips, subjects


def test_calibration_holds_subjects_out_and_widens_for_unlike_ones():
    settings = TrainingSettings(order=1, num_components=1, num_controls=1, ridge=0.0)
    alike, subjects = _clips({"a": 0.1, "b": 0.1, "c": 0.1})
    report = calibrate(alike, subjects, settings, fit_linear_system)
    assert report["calibrated"] and report["subjects"] == ["a", "b", "c"]
    assert 0.6 < report["innovation_temperature"] < 1.6, report["innovation_temperature"]
    unlike, subjects = _clips({"a": 0.05, "b": 0.1, "c": 0.2})
    wide = calibrate(unlike, subjects, settings, fit_linear_system)
    assert wide["innovation_temperature"] > 1.5 * report["innovation_temperature"], \
        "subjects unlike the others need a wider innovation density"


def test_one_subject_is_not_calibrated():
    clips, subjects = _clips({"only": 0.1})
    report = calibrate(clips, subjects, TrainingSettings(order=1, num_components=1),
                       fit_linear_system)
    assert not report["calibrated"] and report["innovation_temperature"] == 1.0


def test_mixture_scores_are_the_shrunk_tempered_log_densities():
    gmm = GaussianMixture(np.array([0.3, 0.7]), RNG.normal(size=(2, 3)),
                          np.stack([np.diag([1.0, 0.1, 2.0]), np.diag([0.5, 0.5, 0.01])]))
    samples = RNG.normal(size=(50, 3))
    scores = mixture_scores(gmm, samples, temperatures=(0.7, 3.0), shrinkages=(0.0, 0.2, 1.0))
    for a, s in enumerate((0.0, 0.2, 1.0)):
        for b, t in enumerate((0.7, 3.0)):
            direct = float(np.sum(tempered(gmm, t, s).log_density(samples)))
            assert abs(scores[a, b] - direct) < 1e-8 * abs(direct), (s, t)


def test_shrinkage_is_chosen_where_held_out_data_leave_the_training_subspace():
    train = RNG.normal(size=(5000, 3)) * [1.0, 1.0, 1e-3]        # the third axis never moves
    held = RNG.normal(size=(2000, 3)) * [1.0, 1.0, 0.3]
    gmm = GaussianMixture(np.ones(1), np.zeros((1, 3)), np.cov(train.T)[None])
    scores = mixture_scores(gmm, held)
    best_shrinkage = SHRINKAGE_GRID[np.unravel_index(int(np.argmax(scores)), scores.shape)[0]]
    assert best_shrinkage > 0, "a collapsed direction must be widened"
