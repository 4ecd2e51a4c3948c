"""solver.resample: output times, exact decimation, slerp and linear interpolation, NaNs."""

from __future__ import annotations

import numpy as np
import pytest

from solver.resample import (resample_motion, resample_points, resample_rotations,
                             resample_times)
from solver.rotations import geodesic_angle, matrix_from_rotvec
from solver.skeleton import Motion, Skeleton


def _skeleton() -> Skeleton:
    return Skeleton(("root", "a", "b"), np.array([-1, 0, 1]),
                    np.array([[0.0, 1.0, 0.0], [0.0, 0.2, 0.0], [0.1, 0.3, 0.0]]))


def _random_motion(num_frames: int, fps: float, seed: int = 0) -> Motion:
    rng = np.random.default_rng(seed)
    rot = matrix_from_rotvec(rng.normal(scale=1.0, size=(num_frames, 3, 3)))
    pos = rng.normal(size=(num_frames, 3, 3))
    return Motion(_skeleton(), rot, pos, fps)


# --- times ------------------------------------------------------------------------------------

@pytest.mark.parametrize("n, fps_in, fps_out, expected", [
    (9, 120.0, 30.0, 3),      # frames 0, 4, 8
    (8, 120.0, 30.0, 2),      # frame 7 is before 8
    (121, 120.0, 50.0, 51),   # 0 .. 1 s inclusive
    (1, 120.0, 30.0, 1),
    (0, 120.0, 30.0, 0),
    (10, 30.0, 120.0, 37),    # upsampling: (10-1)*4 + 1
    (5, 119.88, 29.97, 2),    # ratio 4 in floating point; frame 4 included
])
def test_resample_times_count_and_values(n, fps_in, fps_out, expected):
    t = resample_times(n, fps_in, fps_out)
    np.testing.assert_equal(t.shape, (expected,))
    np.testing.assert_allclose(t, np.arange(expected) / fps_out, rtol=0, atol=0)
    if n:
        np.testing.assert_array_less(t, (n - 1) / fps_in + 1e-9)


@pytest.mark.parametrize("bad", [0.0, -30.0, np.nan, np.inf])
def test_resample_times_rejects_bad_fps(bad):
    with pytest.raises(ValueError):
        resample_times(10, 120.0, bad)
    with pytest.raises(ValueError):
        resample_times(10, bad, 30.0)


def test_resample_times_rejects_bad_count():
    with pytest.raises(ValueError):
        resample_times(-1, 120.0, 30.0)
    with pytest.raises(ValueError):
        resample_times(2.5, 120.0, 30.0)


# --- exact decimation -------------------------------------------------------------------------

def test_integer_ratio_decimation_is_bit_identical():
    motion = _random_motion(121, 120.0)
    out = resample_motion(motion, 30.0)
    np.testing.assert_equal(out.num_frames, 31)
    np.testing.assert_equal(out.fps, 30.0)
    np.testing.assert_array_equal(out.rot_local, motion.rot_local[::4])
    np.testing.assert_array_equal(out.pos_local_m, motion.pos_local_m[::4])
    assert out.skeleton is motion.skeleton


def test_same_fps_is_identity():
    motion = _random_motion(50, 120.0, seed=3)
    out = resample_motion(motion, 120.0)
    np.testing.assert_array_equal(out.rot_local, motion.rot_local)
    np.testing.assert_array_equal(out.pos_local_m, motion.pos_local_m)


def test_same_non_round_fps_is_identity():
    rng = np.random.default_rng(4)
    points = rng.normal(size=(2000, 5, 3))
    np.testing.assert_array_equal(resample_points(points, 119.88, 119.88), points)


def test_upsampling_keeps_input_frames_exactly():
    motion = _random_motion(10, 30.0, seed=1)
    out = resample_motion(motion, 120.0)
    np.testing.assert_array_equal(out.rot_local[::4], motion.rot_local)
    np.testing.assert_array_equal(out.pos_local_m[::4], motion.pos_local_m)


# --- interpolation ----------------------------------------------------------------------------

def test_constant_angular_velocity_is_exact_at_non_integer_ratio():
    fps_in, fps_out, n = 120.0, 50.0, 181
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    omega = 2.0  # rad/s: 1/60 rad between input frames, 3 rad in all (below pi)
    t_in = np.arange(n) / fps_in
    rot = matrix_from_rotvec((omega * t_in)[:, None] * axis)
    out = resample_rotations(rot, fps_in, fps_out)
    t_out = resample_times(n, fps_in, fps_out)
    np.testing.assert_equal(out.shape, (76, 3, 3))
    expected = matrix_from_rotvec((omega * t_out)[:, None] * axis)
    np.testing.assert_allclose(geodesic_angle(out, expected), 0.0, rtol=0, atol=1e-12)
    # and the angle from the start is omega * t
    np.testing.assert_allclose(geodesic_angle(np.eye(3), out), omega * t_out, rtol=0,
                               atol=1e-12)


def test_motion_rotations_per_joint_at_non_integer_ratio():
    fps_in, fps_out, n = 120.0, 50.0, 61
    t_in = np.arange(n) / fps_in
    axes = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.6, 0.8]])
    omegas = np.array([1.0, -3.0, 0.5])
    rotvecs = t_in[:, None, None] * (omegas[:, None] * axes)[None]
    motion = Motion(_skeleton(), matrix_from_rotvec(rotvecs), np.zeros((n, 3, 3)), fps_in)
    out = resample_motion(motion, fps_out)
    t_out = resample_times(n, fps_in, fps_out)
    expected = matrix_from_rotvec(t_out[:, None, None] * (omegas[:, None] * axes)[None])
    np.testing.assert_allclose(geodesic_angle(out.rot_local, expected), 0.0, rtol=0,
                               atol=1e-12)


def test_positions_linear_motion_is_exact():
    fps_in, fps_out, n = 120.0, 50.0, 241
    t_in = np.arange(n) / fps_in
    p0 = np.array([[0.1, 1.0, -0.3], [2.0, 0.0, 0.5]])
    v = np.array([[1.5, -0.2, 0.7], [-0.4, 0.9, 0.0]])
    points = p0[None] + t_in[:, None, None] * v[None]
    out = resample_points(points, fps_in, fps_out)
    t_out = resample_times(n, fps_in, fps_out)
    np.testing.assert_allclose(out, p0[None] + t_out[:, None, None] * v[None], rtol=0,
                               atol=1e-12)


def test_positions_interpolation_weights():
    points = np.array([[[0.0, 0.0, 0.0]], [[3.0, 6.0, 9.0]]])
    out = resample_points(points, 1.0, 3.0)       # times 0, 1/3, 2/3, 1
    np.testing.assert_allclose(out[:, 0], [[0, 0, 0], [1, 2, 3], [2, 4, 6], [3, 6, 9]],
                               rtol=0, atol=1e-15)


# --- NaN --------------------------------------------------------------------------------------

def test_nan_propagates_from_either_neighbour():
    points = np.zeros((5, 2, 3))
    points[:, 0] = np.arange(5)[:, None]
    points[:, 1] = 10.0
    points[2, 0] = np.nan                          # marker 0 missing at frame 2
    points[3, 1, 1] = np.nan                       # one coordinate of marker 1 at frame 3
    out = resample_points(points, 2.0, 3.0)        # input frame u = 2k/3: 0, .67, 1.33, 2, 2.67
    u = np.arange(out.shape[0]) * 2.0 / 3.0
    np.testing.assert_equal(out.shape, (7, 2, 3))
    miss0 = np.isnan(out[:, 0]).all(axis=-1)
    np.testing.assert_array_equal(miss0, (u > 1) & (u < 3))
    miss1 = np.isnan(out[:, 1]).all(axis=-1)
    np.testing.assert_array_equal(miss1, (u > 2) & (u < 4))
    # missing is all-or-nothing per point
    np.testing.assert_array_equal(np.isnan(out).any(axis=-1), np.isnan(out).all(axis=-1))
    # elsewhere the values are the linear ones
    ok = ~miss0
    np.testing.assert_allclose(out[ok, 0, 0], u[ok], rtol=0, atol=1e-12)


def test_nan_on_a_decimated_frame_only_affects_that_frame():
    points = np.arange(9 * 3, dtype=float).reshape(9, 1, 3)
    points[4, 0] = np.nan
    points[5, 0] = np.nan                          # between output frames: must not matter
    out = resample_points(points, 120.0, 30.0)
    np.testing.assert_array_equal(out, points[::4])


# --- shapes -----------------------------------------------------------------------------------

@pytest.mark.parametrize("shape", [(10,), (10, 2), (10, 4, 2), (10, 3, 4)])
def test_resample_points_rejects_bad_shapes(shape):
    with pytest.raises(ValueError):
        resample_points(np.zeros(shape), 120.0, 30.0)


def test_resample_points_keeps_extra_dimensions():
    out = resample_points(np.zeros((9, 2, 5, 3)), 120.0, 30.0)
    np.testing.assert_equal(out.shape, (3, 2, 5, 3))
    np.testing.assert_equal(resample_points(np.zeros((0, 4, 3)), 120.0, 30.0).shape, (0, 4, 3))


@pytest.mark.parametrize("shape", [(10, 3), (10, 3, 4), (10, 2, 4, 3)])
def test_resample_rotations_rejects_bad_shapes(shape):
    with pytest.raises(ValueError):
        resample_rotations(np.zeros(shape), 120.0, 30.0)


def test_resample_motion_rejects_bad_fps():
    motion = _random_motion(5, 120.0)
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError):
            resample_motion(motion, bad)
