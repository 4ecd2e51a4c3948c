"""The live marker likelihood (solver.marker_noise) against hand-computed answers."""

import warnings

import numpy as np
import pytest

from solver.marker_noise import (DEFAULT_SIGMA_M, SIGMA_FLOOR_M, inlier_probability,
                                 nan_median, robust_sigma_m)

RNG = np.random.default_rng(3)


def smooth_track(frames=60, markers=4):
    """Markers swinging 30 cm at 1 Hz, sampled at 30 fps: what a walking limb does."""
    t = np.arange(frames)[:, None, None] / 30.0
    phase = np.arange(markers)[None, :, None]
    return 0.3 * np.sin(2 * np.pi * t + phase) * np.array([1.0, 0.5, 0.2])


def test_the_noise_scale_is_the_white_noise_and_not_the_motion():
    track = smooth_track()
    np.testing.assert_allclose(robust_sigma_m(track), SIGMA_FLOOR_M)
    noisy = track + 0.005 * RNG.standard_normal(track.shape)
    sigma = robust_sigma_m(noisy)
    assert np.all(np.abs(sigma - 0.005) < 0.0015), f"sigma {sigma}, expected about 5 mm"


def test_a_swap_does_not_move_the_noise_scale_and_gaps_leave_it_unknown():
    track = smooth_track() + 0.005 * RNG.standard_normal((60, 4, 3))
    swapped = track.copy()
    swapped[30, [0, 1]] = swapped[30, [1, 0]]
    np.testing.assert_allclose(robust_sigma_m(swapped), robust_sigma_m(track), rtol=0.3)
    gappy = track.copy()
    gappy[::2, 2] = np.nan                       # no five samples in a row: no estimate
    assert np.isnan(robust_sigma_m(gappy)[2]) and not np.isnan(robust_sigma_m(gappy)[0])
    assert np.all(np.isnan(robust_sigma_m(track[:5])))
    assert DEFAULT_SIGMA_M > SIGMA_FLOOR_M


def test_inlier_probability_takes_the_near_and_drops_the_far():
    cov = np.broadcast_to(0.01 ** 2 * np.eye(3), (3, 3, 3))
    error = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [1.0, 0.0, 0.0]])
    p = inlier_probability(error, cov)
    assert p[0] > 0.999 and p[1] > 0.99 and p[2] < 1e-6, p
    wide = np.broadcast_to(0.5 ** 2 * np.eye(3), (1, 3, 3))
    assert inlier_probability(error[2:], wide)[0] > 0.5, "a wide prediction takes in 1 m"


def test_nan_median_is_numpys():
    for _ in range(100):
        a = RNG.normal(size=(RNG.integers(1, 9), RNG.integers(1, 9)))
        a[RNG.random(a.shape) < 0.3] = np.nan
        for axis in (0, 1):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                np.testing.assert_allclose(nan_median(a, axis), np.nanmedian(a, axis=axis))


def test_an_observations_whitening_and_its_vague_covariance():
    from solver.marker_noise import VAGUE_OBSERVATION_M, observation_whitening
    ray = np.array([0.6, 0.0, 0.8])
    info = (np.eye(3) - np.outer(ray, ray)) / 0.01 ** 2    # a ray, 1 cm across
    full = np.diag([1.0, 4.0, 9.0]) / 0.02 ** 2            # a Gaussian point
    whitening, covariance = observation_whitening(np.stack([info, full]))
    np.testing.assert_allclose(whitening @ whitening, [info, full], atol=1e-6)
    np.testing.assert_allclose(whitening, np.swapaxes(whitening, 1, 2), atol=1e-9)
    # nothing is seen along the ray: the arrival test is vague there, exact across it
    assert ray @ covariance[0] @ ray == pytest.approx(VAGUE_OBSERVATION_M ** 2)
    side = np.array([0.0, 1.0, 0.0])
    assert side @ covariance[0] @ side == pytest.approx(0.01 ** 2)
    np.testing.assert_allclose(covariance[1], np.linalg.inv(full))
    for bad in (-np.eye(3), np.triu(np.ones((3, 3))), np.full((3, 3), np.nan)):
        with pytest.raises(ValueError):
            observation_whitening(bad[None])
