"""A marker seen as rays (`capture.ray_observation`)."""

import numpy as np
import pytest

from capture.ray_observation import blob_observations, pixel_rays, rays_information
from capture.synthetic_rig import look_at_camera

POINT_M = np.array([0.3, 1.2, -0.4])


def _cameras():
    return [look_at_camera(f"cam{i}", [x, 1.5, 4.0], [0.0, 1.0, 0.0]) for i, x in
            enumerate((-0.75, 0.75))]


def test_a_pixels_ray_passes_through_the_point_it_sees():
    for cam in _cameras():
        origin, d = pixel_rays(cam, cam.undistort(cam.project(POINT_M[None])))
        offset = POINT_M - origin
        assert np.linalg.norm(offset - (offset @ d[0]) * d[0]) < 1e-9
        assert offset @ d[0] > 0                            # in front of the camera
        assert np.linalg.norm(d[0]) == pytest.approx(1.0)


def test_two_rays_meet_at_the_point_and_one_ray_gives_the_point_nearest_the_prediction():
    rays = [pixel_rays(c, c.undistort(c.project(POINT_M[None]))) for c in _cameras()]
    origins = np.stack([o for o, _ in rays])
    directions = np.concatenate([d for _, d in rays])
    near = POINT_M + np.array([0.1, -0.2, 0.3])
    info, point = rays_information(origins, directions, np.array([0.01, 0.02]), near)
    np.testing.assert_allclose(point, POINT_M, atol=1e-9)
    assert np.linalg.matrix_rank(info) == 3
    # one ray: nothing along it, 1 / sigma^2 across it; the point is the ray's nearest to near
    info, point = rays_information(origins[:1], directions[:1], np.array([0.01]), near)
    d = directions[0]
    assert d @ info @ d == pytest.approx(0.0, abs=1e-6)
    side = np.cross(d, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    assert side @ info @ side == pytest.approx(1e4)
    expected = origins[0] + ((near - origins[0]) @ d) * d
    np.testing.assert_allclose(point, expected, atol=1e-9)


def _views(markers_m, blobs_m):
    """Each view's blobs (the projections of ``blobs_m``, radius 3 px) and the markers'
    predicted pixels."""
    cams = _cameras()
    blobs = [c.undistort(c.project(blobs_m)) for c in cams]
    radii = [np.full(len(blobs_m), 3.0) for _ in cams]
    expected_px = np.stack([c.undistort(c.project(markers_m)) for c in cams])
    return cams, blobs, radii, expected_px


def test_a_marker_takes_only_a_blob_certain_to_be_its_own():
    gate_m = np.full(2, 0.05)
    near = POINT_M + np.array([0.003, 0.0, 0.0])       # the prediction, 3 mm off
    far = POINT_M + np.array([0.6, 0.0, 0.0])           # another lost marker, far away
    expected = np.stack([near, far])
    # the marker's own spot alone in both views: its point, from the two rays
    cams, blobs, radii, px = _views(expected, POINT_M[None])
    points, info = blob_observations(cams, blobs, radii, expected, px, [0, 1], gate_m)
    np.testing.assert_allclose(points[0], POINT_M, atol=1e-3)
    assert np.linalg.matrix_rank(info[0]) == 3
    assert np.isnan(points[1]).all() and np.isnan(info[1]).all()        # no blob reaches it
    # a claimed blob in view 0: one ray left, from view 1
    claimed = [np.array([True]), np.array([False])]
    points, info = blob_observations(cams, blobs, radii, expected, px, [0], gate_m, claimed)
    assert np.linalg.matrix_rank(info[0], tol=1e-6 * np.abs(info[0]).max()) == 2
    # a second blob within a 10 cm gate: the marker could be either, so it takes neither
    beside = POINT_M + np.array([0.10, 0.0, 0.0])      # ~13 px away in both views
    cams, blobs, radii, px = _views(expected, np.stack([POINT_M, beside]))
    points, _ = blob_observations(cams, blobs, radii, expected, px, [0], np.full(2, 0.10))
    assert np.isnan(points[0]).all()
    # the same without the gate's reach to the second blob (a tight gate): taken again
    points, _ = blob_observations(cams, blobs, radii, expected, px, [0], np.full(2, 0.001))
    np.testing.assert_allclose(points[0], POINT_M, atol=1e-3)


def test_a_blob_two_unlabelled_markers_could_be_goes_to_neither():
    a = POINT_M + np.array([0.002, 0.0, 0.0])
    b = POINT_M + np.array([-0.002, 0.0, 0.0])
    expected = np.stack([a, b])
    cams, blobs, radii, px = _views(expected, POINT_M[None])
    points, _ = blob_observations(cams, blobs, radii, expected, px, [0, 1], np.full(2, 0.05))
    assert np.isnan(points).all()
    # asked for one of them only, the other being labelled elsewhere: that one takes it
    points, _ = blob_observations(cams, blobs, radii, expected, px, [0], np.full(2, 0.05))
    assert not np.isnan(points[0]).any() and np.isnan(points[1]).all()


def test_a_prediction_outside_the_blob_but_within_the_gate_takes_no_ray():
    expected = (POINT_M + np.array([0.0, 0.06, 0.0]))[None]    # ~8 px, beyond the 6 px reach
    cams, blobs, radii, px = _views(expected, POINT_M[None])
    points, _ = blob_observations(cams, blobs, radii, expected, px, [0], np.full(1, 0.10))
    assert np.isnan(points).all()
