"""The live marker likelihood (solver.marker_noise) against hand-computed answers."""

import warnings

import numpy as np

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
