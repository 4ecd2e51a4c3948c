"""The blobs' centroid noise measured from the bootstrap on, and the tolerances it sets
(`capture.blob_noise`, `StereoMarkerPipeline`)."""

import numpy as np
import pytest

from capture.blob_noise import NOISE_SIGMAS, epipolar_sigma_px, noise_tolerances_px
from capture.stereo_pipeline import StereoMarkerPipeline
from capture.synthetic_rig import RigSettings, render_views, take_from_motion


@pytest.mark.parametrize("sigma", [0.05, 0.5, 1.0, 1.4])
def test_the_scale_of_distances_cut_at_the_tolerance_is_recovered(sigma):
    e = np.random.default_rng(0).normal(0.0, sigma, 20000)
    kept = e[np.abs(e) < 2.0]                  # what a 2 px tolerance lets through
    assert epipolar_sigma_px(kept, 2.0) == pytest.approx(sigma, rel=0.05)


def test_distances_cut_at_different_tolerances_measure_one_scale():
    rng = np.random.default_rng(1)
    e = rng.normal(0.0, 1.5, 40000)
    tight, wide = e[:20000], e[20000:]
    tight, wide = tight[np.abs(tight) < 2.0], wide[np.abs(wide) < 4.5]
    cuts = np.concatenate([np.full(len(tight), 2.0), np.full(len(wide), 4.5)])
    assert epipolar_sigma_px(np.concatenate([tight, wide]), cuts) == pytest.approx(1.5, rel=0.03)
    # taken as if all were cut at the wide tolerance, the tight ones pull the scale down
    assert epipolar_sigma_px(np.concatenate([tight, wide]), 4.5) < 1.4


def test_too_few_distances_measure_nothing_and_keep_the_tolerances():
    assert np.isnan(epipolar_sigma_px(np.full(5, 0.3), 2.0))
    assert noise_tolerances_px(float("nan"), 2.0, 1.5) == (2.0, 1.5)


def test_tolerances_follow_the_noise_but_never_fall_below_the_settings():
    assert noise_tolerances_px(0.1, 2.0, 1.5) == (2.0, 1.5)
    epipolar, reprojection = noise_tolerances_px(1.5, 2.0, 1.5)
    assert epipolar == pytest.approx(NOISE_SIGMAS * 1.5)
    assert reprojection == pytest.approx(NOISE_SIGMAS * 1.5 / np.sqrt(2.0))


def _measured(cmu, jitter_px):
    motion, markers = cmu
    take = take_from_motion(motion.frames(0, 10), markers,
                            RigSettings(rest_s=0.5, spot_jitter_px=jitter_px))
    pipeline = StereoMarkerPipeline.for_marker_set(*take.cameras, markers, motion.skeleton,
                                                   take.fps)
    rng = np.random.default_rng(3)
    for i in range(int(round(0.6 * take.fps))):
        images, _ = render_views(take, i, rng)
        pipeline.process(images[0], images[1], int(take.timestamps_ns[i]), i)
    return pipeline


def test_the_pipeline_measures_the_jitter_at_the_bootstrap_and_widens_its_tolerances(cmu):
    clean, jittered = _measured(cmu, 0.0), _measured(cmu, 1.0)
    assert clean.blob_noise_px < 0.2
    assert clean.tolerances_px == (clean.settings.epipolar_tol_px,
                                   clean.settings.reprojection_tol_px)
    assert 0.7 < jittered.blob_noise_px < 2.0
    assert jittered.tolerances_px[0] > jittered.settings.epipolar_tol_px
    assert jittered.tolerances_px[1] > jittered.settings.reprojection_tol_px
    jittered.reset()
    assert np.isnan(jittered.blob_noise_px)
    assert jittered.tolerances_px == (2.0, 1.5)


def test_the_noise_is_measured_on_after_the_bootstrap_until_it_is_settled(cmu):
    """A pixel of jitter per axis in each view is an epipolar scale of about sqrt(2) px; the
    bootstrap's first distances, cut at 2 px, cannot tell it well, the labelled markers'
    pairs that follow can."""
    motion, markers = cmu
    take = take_from_motion(motion.frames(0, 40), markers,
                            RigSettings(rest_s=0.5, spot_jitter_px=1.0))
    pipeline = StereoMarkerPipeline.for_marker_set(*take.cameras, markers, motion.skeleton,
                                                   take.fps)
    rng = np.random.default_rng(3)
    for i in range(take.num_frames):
        images, _ = render_views(take, i, rng)
        pipeline.process(images[0], images[1], int(take.timestamps_ns[i]), i)
        if pipeline.noise_settled:
            break
    assert pipeline.noise_settled, "the noise was never settled"
    assert not pipeline.labeller.bootstrapping
    assert pipeline.blob_noise_px == pytest.approx(np.sqrt(2.0), rel=0.1)
    assert pipeline.tolerances_px[0] == pytest.approx(NOISE_SIGMAS * pipeline.blob_noise_px)
