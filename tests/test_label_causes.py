"""`bench.cameras.bench_labelling.label_causes`: why a frame's labels are wrong or missing, read
from the stereo pipeline's `FrameStats` of a real rendered frame, and the cases made from it."""

from dataclasses import replace

import numpy as np
import pytest

from bench.cameras.bench_labelling import CAUSES, label_causes, undistorted_px
from capture.stereo_pipeline import StereoMarkerPipeline
from capture.synthetic_rig import RigSettings, render_views, take_from_motion


@pytest.fixture(scope="module")
def tracked_frame(cmu):
    """The first tracking frame of the bundled take on the rig (front view, clean), with
    every marker labelled right: its take, index, stats and drawn markers."""
    motion, markers = cmu
    take = take_from_motion(motion.frames(0, 30), markers,
                            replace(RigSettings(), transition_s=0.5))
    pipeline = StereoMarkerPipeline.for_marker_set(*take.cameras, markers, motion.skeleton,
                                                   take.fps)
    rng = np.random.default_rng(0)
    for i in range(take.num_frames):
        images, drawn = render_views(take, i, rng)
        frame = pipeline.process(images[0], images[1], int(take.timestamps_ns[i]), i)
        stats = pipeline.last_stats
        if stats.bootstrapping:
            continue
        truth = take.markers_world_m[i]
        error = np.linalg.norm(frame.positions_world_m - truth, axis=1)
        if np.all(error[frame.observed()] < 1e-3) and frame.observed().sum() > 20:
            return take, i, stats, drawn
    pytest.fail("no tracking frame with every label right")


def _causes(tracked_frame, stats):
    take, i, _, drawn = tracked_frame
    of = stats.point_of_marker
    truth = take.markers_world_m[i]
    labelled = np.where((of >= 0)[:, None], stats.points_world_m[np.maximum(of, 0)], np.nan)
    correct = (of >= 0) & (np.linalg.norm(labelled - truth, axis=1) < 1e-3)
    clear = drawn[0] & drawn[1]
    return label_causes(stats, undistorted_px(take, i), drawn, correct, clear, 0.0)


def test_the_stats_carry_what_the_causes_need(tracked_frame):
    take, i, stats, drawn = tracked_frame
    assert stats.blobs_of_point.shape == (stats.points, 2)
    assert [len(r) for r in stats.blob_radii_px] == [stats.blobs0, stats.blobs1]
    assert 0 < stats.blobs0 <= drawn[0].sum() and 0 < stats.blobs1 <= drawn[1].sum()  # clean
    of = stats.point_of_marker
    assert len(np.unique(of[of >= 0])) == stats.labelled       # one point a marker
    np.testing.assert_allclose(stats.points_world_m[of[of >= 0]],
                               take.markers_world_m[i][of >= 0], atol=1e-3)
    assert stats.ghosts == stats.points - stats.labelled >= 0
    assert stats.predicted_world_m is None             # nothing was given to follow


def test_right_labels_have_no_cause(tracked_frame):
    _, _, stats, drawn = tracked_frame
    causes = _causes(tracked_frame, stats)
    assert set(causes) == set(CAUSES)
    unlabelled_clear = np.sum(drawn[0] & drawn[1] & (stats.point_of_marker < 0))
    assert sum(causes[c] for c in CAUSES if c.startswith("wrong")) == 0
    assert sum(causes[c] for c in CAUSES if c.startswith("missed")) == unlabelled_clear


def test_a_swap_a_refusal_a_theft_and_an_unpaired_marker(tracked_frame):
    _, _, stats, _ = tracked_frame
    of = stats.point_of_marker
    a, b, c, d = np.flatnonzero(of >= 0)[:4]
    base = _causes(tracked_frame, stats)

    swapped = of.copy()
    swapped[[a, b]] = of[[b, a]]
    got = _causes(tracked_frame, stats._replace(point_of_marker=swapped))
    assert got["wrong_swap"] == base["wrong_swap"] + 2

    refused = of.copy()
    refused[c] = -1                                   # its own point left free
    got = _causes(tracked_frame, stats._replace(point_of_marker=refused))
    assert got["missed_refused"] == base["missed_refused"] + 1

    stolen = of.copy()
    stolen[[c, d]] = [-1, of[c]]                      # d took c's point
    got = _causes(tracked_frame, stats._replace(point_of_marker=stolen))
    assert got["missed_taken"] == base["missed_taken"] + 1
    assert got["wrong_swap"] == base["wrong_swap"] + 1

    keep = np.flatnonzero(np.arange(stats.points) != of[c])   # c's point never made
    renumber = np.full(stats.points, -1)
    renumber[keep] = np.arange(len(keep))
    unpaired = np.where(of >= 0, renumber[np.maximum(of, 0)], -1)
    got = _causes(tracked_frame, stats._replace(
        points_world_m=stats.points_world_m[keep], blobs_of_point=stats.blobs_of_point[keep],
        point_of_marker=unpaired))
    assert got["missed_unpaired"] == base["missed_unpaired"] + 1
