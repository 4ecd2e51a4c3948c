"""Lost markers found again by shape and only where uncontested (`capture.reacquisition`)."""

import numpy as np

from capture.reacquisition import (eliminated_points, reacquire, shape_matches,
                                   uncontested_points)

#: A hand's three markers, 6 cm apart, as the body predicts them.
HAND_M = np.array([[0.0, 0.0, 0.0], [0.06, 0.0, 0.0], [0.0, 0.06, 0.0]])
ALL_NEIGHBOURS = ~np.eye(3, dtype=bool)


def test_a_lost_group_is_matched_by_its_shape_not_by_the_nearest_point():
    # The hand is really 5 cm to the left (-x) of its prediction: marker 1's point sits right on
    # marker 0's prediction, and nearest-point assignment would give it to marker 0.
    points = HAND_M + np.array([-0.06, 0.0, 0.0])
    lost = np.ones(3, dtype=bool)
    of = shape_matches(HAND_M, points, np.full(3, -1), lost, ALL_NEIGHBOURS, np.full(3, 0.15),
                       0.03)
    np.testing.assert_array_equal(of, [0, 1, 2])


def test_a_group_with_one_marker_in_sight_is_left_to_the_single_rule():
    points = HAND_M[:1] + 0.01
    of = shape_matches(HAND_M, points, np.full(3, -1), np.ones(3, dtype=bool), ALL_NEIGHBOURS,
                       np.full(3, 0.15), 0.03)
    np.testing.assert_array_equal(of, [-1, -1, -1])


def test_a_point_two_lost_markers_could_take_is_neither_s():
    expected = np.array([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0], [1.0, 0.0, 0.0]])
    points = np.array([[0.04, 0.0, 0.0], [1.01, 0.0, 0.0]])
    of = uncontested_points(expected, points, np.full(3, -1), np.ones(3, dtype=bool),
                            np.full(3, 0.05))
    np.testing.assert_array_equal(of, [-1, -1, 1])


def test_tracked_labels_and_their_points_are_left_alone():
    expected = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    points = np.array([[0.01, 0.0, 0.0], [0.52, 0.0, 0.0]])
    # marker 0 is tracked and holds point 1 (whatever its prediction); marker 1 is lost and
    # may not take it, and point 0 is beyond its search
    of = reacquire(expected, points, np.array([1, -1]), np.array([False, True]),
                   np.zeros((2, 2), dtype=bool), np.full(2, 0.05), 0.03)
    np.testing.assert_array_equal(of, [1, -1])


def test_markers_without_a_prediction_take_no_point():
    expected = np.array([[np.nan] * 3, [0.0, 0.0, 0.0]])
    points = np.array([[0.0, 0.0, 0.01]])
    of = reacquire(expected, points, np.full(2, -1), np.ones(2, dtype=bool),
                   ~np.eye(2, dtype=bool), np.full(2, 0.05), 0.03)
    np.testing.assert_array_equal(of, [-1, 0])


def test_a_contested_point_goes_to_a_marker_much_the_nearer():
    expected = np.array([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0]])
    points = np.array([[0.01, 0.0, 0.0]])          # 1 cm from marker 0, 7 cm from marker 1
    lost = np.ones(2, dtype=bool)
    near = uncontested_points(expected, points, np.full(2, -1), lost, np.full(2, 0.1), 0.25)
    np.testing.assert_array_equal(near, [0, -1])
    # at a ratio below 1/7 the same point is a contest
    strict = uncontested_points(expected, points, np.full(2, -1), lost, np.full(2, 0.1), 0.1)
    np.testing.assert_array_equal(strict, [-1, -1])


def _reach_bounds(reach_m: np.ndarray) -> np.ndarray:
    """(M, M, 2) bounds from 0 to ``reach_m`` (M, M): markers on bones far apart."""
    return np.stack([np.zeros_like(reach_m), reach_m], axis=2)


#: Hips, head, hand and foot: the farthest each two can be apart, metres.
BODY_REACH_M = np.array([[0.0, 0.55, 1.0, 1.0],
                         [0.55, 0.0, 1.1, 1.5],
                         [1.0, 1.1, 0.0, 2.0],
                         [1.0, 1.5, 2.0, 0.0]])


def test_a_lost_marker_takes_the_one_free_point_only_it_can_reach():
    # hips and head labelled (points 0, 1); hand and foot lost. The point by the ground is
    # 1.45 m from the head, beyond the hand's reach: it can only be the foot's.
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.6, 0.0], [0.1, -0.85, 0.0]])
    lost = np.array([False, False, True, True])
    of = eliminated_points(points, np.array([0, 1, -1, -1]), lost, _reach_bounds(BODY_REACH_M),
                           0.01)
    np.testing.assert_array_equal(of, [0, 1, -1, 2])


def test_a_free_point_two_lost_markers_can_reach_is_neither_s():
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.6, 0.0], [0.3, 0.0, 0.0]])   # by the hips
    lost = np.array([False, False, True, True])
    of = eliminated_points(points, np.array([0, 1, -1, -1]), lost, _reach_bounds(BODY_REACH_M),
                           0.01)
    np.testing.assert_array_equal(of, [0, 1, -1, -1])


def test_a_lost_marker_with_two_free_points_in_reach_takes_neither():
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.6, 0.0], [0.1, -0.85, 0.0], [-0.1, -0.85, 0.0]])
    lost = np.array([False, False, False, True])
    of = eliminated_points(points, np.array([0, 1, -1, -1]), lost, _reach_bounds(BODY_REACH_M),
                           0.01)
    np.testing.assert_array_equal(of, [0, 1, -1, -1])


def test_elimination_needs_a_labelled_marker_and_leaves_the_tracked_alone():
    points = np.array([[0.1, -0.85, 0.0]])
    bounds = _reach_bounds(BODY_REACH_M)
    # nothing labelled: nothing to measure the point against
    none = eliminated_points(points, np.full(4, -1), np.ones(4, dtype=bool), bounds, 0.01)
    np.testing.assert_array_equal(none, [-1, -1, -1, -1])
    # the foot was seen in the last frame (not lost): its gate, not elimination, decides
    tracked = eliminated_points(np.vstack([[0.0, 0.0, 0.0], points]), np.array([0, -1, -1, -1]),
                                np.array([False, True, True, False]), bounds, 0.01)
    np.testing.assert_array_equal(tracked, [0, -1, -1, -1])
