"""Each convention of solver/conventions.py against answers worked out by hand."""

import numpy as np
from scipy.spatial.transform import Rotation

from solver import conventions, rotations


def test_world_is_y_up():
    np.testing.assert_array_equal(conventions.WORLD_UP, [0.0, 1.0, 0.0])
    assert conventions.UP_AXIS_INDEX == 1


def test_matrices_act_on_column_vectors_right_handed():
    # +90 deg about Z takes +X to +Y (right-handed, column vectors).
    r = rotations.matrix_about_axis("Z", np.pi / 2)
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    # +90 deg about X takes +Y to +Z; about Y takes +Z to +X.
    np.testing.assert_allclose(rotations.matrix_about_axis("X", np.pi / 2) @ [0, 1, 0],
                               [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(rotations.matrix_about_axis("Y", np.pi / 2) @ [0, 0, 1],
                               [1, 0, 0], atol=1e-15)


def test_quaternions_are_wxyz():
    # 90 deg about Z: (cos 45, 0, 0, sin 45).
    q = rotations.quat_from_matrix(rotations.matrix_about_axis("Z", np.pi / 2))
    np.testing.assert_allclose(q, [np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)], atol=1e-15)
    np.testing.assert_allclose(rotations.matrix_from_quat(q),
                               rotations.matrix_about_axis("Z", np.pi / 2), atol=1e-15)


def test_euler_order_multiplies_left_to_right():
    a = np.deg2rad([30.0, -20.0, 75.0])
    expected = (rotations.matrix_about_axis("Z", a[0]) @ rotations.matrix_about_axis("Y", a[1])
                @ rotations.matrix_about_axis("X", a[2]))
    np.testing.assert_allclose(rotations.matrix_from_euler(a, "ZYX"), expected, atol=1e-15)
    # SciPy's intrinsic (upper-case) sequence is the same convention.
    np.testing.assert_allclose(Rotation.from_euler("ZYX", a).as_matrix(), expected, atol=1e-15)


def test_asf_unit_is_one_over_point_four_five_inch():
    np.testing.assert_allclose(conventions.METRES_PER_CMU_ASF_UNIT, 0.056444, rtol=1e-5)
    assert conventions.NS_PER_S == 10**9
