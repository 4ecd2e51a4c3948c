"""Merged blobs (`capture.merges`): which label a merged blob's point had, and which marker
it hid."""

import numpy as np

from capture.merges import blob_radii_px, merged_pairs

NAN = np.nan


def frame(expected0, expected1=None):
    """Two views of three blobs (10, 10), (50, 10), (90, 10) of radius 2.5, the three points
    each matched to the same blob index in both; markers 0 and 1 labelled to points 0 and 1,
    marker 2 unlabelled; ``expected`` (3, 2) the markers' predicted pixels per view."""
    blobs = np.array([[10.0, 10.0], [50.0, 10.0], [90.0, 10.0]])
    radii = np.full(3, 2.5)
    expected1 = expected0 if expected1 is None else expected1
    return (np.array([0, 1, -1]), (np.arange(3), np.arange(3)), (blobs, blobs), (radii, radii),
            np.stack([np.asarray(expected0, float), np.asarray(expected1, float)]))


def test_a_hidden_marker_predicted_on_a_labelled_blob_nearer_than_its_owner_is_named():
    # marker 2 predicted 1 px from blob 1, whose marker 1 is predicted 3 px from it
    args = frame([[10, 10], [53, 10], [51, 10]])
    assert merged_pairs(*args) == [(1, 2)]


def test_a_hidden_marker_farther_than_the_owners_prediction_is_not_a_merge():
    args = frame([[10, 10], [50.5, 10], [53, 10]])
    assert merged_pairs(*args) == []


def test_a_hidden_marker_out_of_every_blobs_reach_is_not_a_merge():
    # reach: the blob's radius plus the view's median, 5 px
    args = frame([[10, 10], [58, 10], [56, 10]])
    assert merged_pairs(*args) == []


def test_either_view_names_the_merge_and_unknown_predictions_are_none():
    args = frame([[10, 10], [50, 10], [NAN, NAN]], [[10, 10], [52, 10], [50.5, 10]])
    assert merged_pairs(*args) == [(1, 2)]
    args = frame([[10, 10], [50, 10], [NAN, NAN]])
    assert merged_pairs(*args) == []


def test_nothing_to_merge_without_labels_or_without_hidden_markers():
    args = list(frame([[10, 10], [53, 10], [51, 10]]))
    args[0] = np.array([-1, -1, -1])
    assert merged_pairs(*args) == []
    args[0] = np.array([0, 1, 2])
    assert merged_pairs(*args) == []


def test_blob_radius_is_the_disc_of_its_area():
    np.testing.assert_allclose(blob_radii_px([np.pi * 4, np.pi]), [2.0, 1.0])
