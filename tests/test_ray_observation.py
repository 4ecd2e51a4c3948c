"""A marker seen as rays (`capture.ray_observation`)."""

import numpy as np
import pytest

from capture.ray_observation import pixel_rays, rays_information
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
