"""Rotation maths as free functions over arrays, batched over leading ``...`` dimensions.

Conventions (see `solver.conventions`): matrices act on column vectors; rotation vectors are
axis * angle in radians; quaternions are ``(w, x, y, z)``; Euler order strings multiply left to
right (``"ZYX"`` -> ``Rz @ Ry @ Rx``). Names are target-from-source (``matrix_from_rotvec``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from solver.conventions import UP_AXIS_INDEX
from solver.kernels import SMALL_ANGLE_RAD as _SMALL_ANGLE
from solver.kernels import rodrigues

_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}
#: A change of rotation between two frames larger than this is a jump, not motion
#: (`continuous_rotvecs`).
ROTATION_JUMP_RAD = np.pi / 2
_JUMP_COS = np.cos(ROTATION_JUMP_RAD / 2)


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix: ``skew(a) @ b == cross(a, b)``. v: (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def matrix_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues' formula (`solver.kernels.rodrigues`). rotvec: (..., 3) radians ->
    (..., 3, 3)."""
    rotvec = np.asarray(rotvec, dtype=float)
    flat = np.ascontiguousarray(rotvec.reshape(-1, 3))
    return rodrigues(flat).reshape(rotvec.shape[:-1] + (3, 3))


def rotvec_from_matrix(matrix: np.ndarray) -> np.ndarray:
    """Inverse of `matrix_from_rotvec`, angle in [0, pi]. matrix: (..., 3, 3) -> (..., 3)."""
    matrix = np.asarray(matrix, dtype=float)
    lead = matrix.shape[:-2]
    flat = Rotation.from_matrix(matrix.reshape(-1, 3, 3)).as_rotvec()
    return flat.reshape(lead + (3,))


def quat_from_matrix(matrix: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0``. matrix: (..., 3, 3) -> (..., 4)."""
    matrix = np.asarray(matrix, dtype=float)
    lead = matrix.shape[:-2]
    q = Rotation.from_matrix(matrix.reshape(-1, 3, 3)).as_quat(scalar_first=True)
    q = np.where(q[:, :1] < 0.0, -q, q)
    return q.reshape(lead + (4,))


def matrix_from_quat(quat_wxyz: np.ndarray) -> np.ndarray:
    """quat_wxyz: (..., 4), need not be normalised -> (..., 3, 3)."""
    quat_wxyz = np.asarray(quat_wxyz, dtype=float)
    lead = quat_wxyz.shape[:-1]
    m = Rotation.from_quat(quat_wxyz.reshape(-1, 4), scalar_first=True).as_matrix()
    return m.reshape(lead + (3, 3))


def matrix_about_axis(axis: str, angle_rad: np.ndarray) -> np.ndarray:
    """Elementary rotation about ``"X"``, ``"Y"`` or ``"Z"``. angle_rad: (...) -> (..., 3, 3)."""
    angle_rad = np.asarray(angle_rad, dtype=float)
    i = _AXIS_INDEX[axis.upper()]
    j, k = (i + 1) % 3, (i + 2) % 3
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    out = np.zeros(angle_rad.shape + (3, 3))
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., j, k] = -s
    out[..., k, j] = s
    return out


def matrix_from_euler(angles_rad: np.ndarray, order: str) -> np.ndarray:
    """``R = R_order[0](a[...,0]) @ R_order[1](a[...,1]) @ ...`` for any number of axes.

    angles_rad: (..., len(order)) radians; order: letters from ``XYZ``, e.g. ``"ZYX"`` or
    ``"ZXY"`` (BVH channel order) or ``"X"`` (a one-dof ASF bone). Returns (..., 3, 3).
    """
    angles_rad = np.asarray(angles_rad, dtype=float)
    if angles_rad.shape[-1] != len(order):
        raise ValueError(f"{angles_rad.shape[-1]} angles for Euler order {order!r}")
    out = np.broadcast_to(np.eye(3), angles_rad.shape[:-1] + (3, 3)).copy()
    for n, axis in enumerate(order):
        out = out @ matrix_about_axis(axis, angles_rad[..., n])
    return out


def euler_from_matrix(matrix: np.ndarray, order: str) -> np.ndarray:
    """Inverse of `matrix_from_euler` for three distinct axes; middle angle in [-pi/2, pi/2].

    matrix: (..., 3, 3) -> (..., 3) radians.
    """
    if len(order) != 3 or len(set(order.upper())) != 3:
        raise ValueError(f"euler_from_matrix needs three distinct axes, got {order!r}")
    matrix = np.asarray(matrix, dtype=float)
    lead = matrix.shape[:-2]
    # SciPy: upper-case axes are intrinsic, which multiply left to right as ours do.
    angles = Rotation.from_matrix(matrix.reshape(-1, 3, 3)).as_euler(order.upper())
    return angles.reshape(lead + (3,))


def right_jacobian(rotvec: np.ndarray) -> np.ndarray:
    """Right Jacobian of SO(3): ``exp(w + dw) ~= exp(w) @ exp(right_jacobian(w) @ dw)``.

    rotvec: (..., 3) -> (..., 3, 3).
    """
    rotvec = np.asarray(rotvec, dtype=float)
    theta = np.linalg.norm(rotvec, axis=-1)
    small = theta < _SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    # b = (1 - cos t)/t^2, c = (t - sin t)/t^3
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(t)) / (t * t))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0, (t - np.sin(t)) / (t * t * t))
    k = skew(rotvec)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye - b[..., None, None] * k + c[..., None, None] * (k @ k)


def yaw_matrix(heading_rad: np.ndarray) -> np.ndarray:
    """Rotation about the world up axis by the heading angle. (...) -> (..., 3, 3)."""
    return matrix_about_axis("XYZ"[UP_AXIS_INDEX], heading_rad)


def heading_from_matrix(matrix: np.ndarray) -> np.ndarray:
    """The heading about world up of `heading_tilt_from_matrix`, alone (the twist angle of
    the swing-twist decomposition about Y), in (-pi, pi]. matrix: (..., 3, 3) -> (...)."""
    q = quat_from_matrix(matrix)
    heading = 2.0 * np.arctan2(q[..., 2], q[..., 0])
    return np.where(heading > np.pi, heading - 2.0 * np.pi, heading)


def heading_tilt_from_matrix(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split a root rotation into heading about world up and a tilt with no up component.

    ``matrix == yaw_matrix(heading) @ matrix_from_rotvec(tilt)`` where ``tilt[..., 1] == 0``
    (swing-twist decomposition about Y). The heading is in (-pi, pi]; unwrap it over time with
    `numpy.unwrap`. matrix: (..., 3, 3) -> heading (...), tilt (..., 3).
    """
    heading = heading_from_matrix(matrix)
    tilt_matrix = np.swapaxes(yaw_matrix(heading), -1, -2) @ matrix
    tilt = rotvec_from_matrix(tilt_matrix)
    tilt[..., UP_AXIS_INDEX] = 0.0
    return heading, tilt


def relative_rotvec(reference: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``log(reference^T @ matrix)``: matrix as a rotation vector relative to a reference."""
    return rotvec_from_matrix(np.swapaxes(reference, -1, -2) @ matrix)


def slerp(matrix_a: np.ndarray, matrix_b: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Geodesic interpolation ``a @ exp(weight * log(a^T b))``; weight (...) in [0, 1]."""
    delta = relative_rotvec(matrix_a, matrix_b)
    return matrix_a @ matrix_from_rotvec(np.asarray(weight)[..., None] * delta)


def geodesic_angle(matrix_a: np.ndarray, matrix_b: np.ndarray) -> np.ndarray:
    """Angle in radians of ``a^T b`` (the geodesic distance on SO(3)). -> (...)."""
    rel = np.swapaxes(matrix_a, -1, -2) @ matrix_b
    # atan2(2 sin t, 2 cos t) keeps full precision near 0 and pi, where arccos does not.
    two_sin = np.linalg.norm(np.stack([rel[..., 2, 1] - rel[..., 1, 2],
                                       rel[..., 0, 2] - rel[..., 2, 0],
                                       rel[..., 1, 0] - rel[..., 0, 1]], axis=-1), axis=-1)
    two_cos = np.trace(rel, axis1=-2, axis2=-1) - 1.0
    return np.arctan2(two_sin, two_cos)


def chordal_mean(matrices: np.ndarray, axis: int = 0) -> np.ndarray:
    """Rotation nearest (Frobenius) to the arithmetic mean of matrices along ``axis``."""
    mean = np.mean(matrices, axis=axis)
    u, _, vt = np.linalg.svd(mean)
    det = np.linalg.det(u @ vt)
    d = np.ones(mean.shape[:-1])
    d[..., -1] = det
    return (u * d[..., None, :]) @ vt


def continuous_rotvecs(matrices: np.ndarray) -> np.ndarray:
    """Rotation vectors of a sequence of rotations, continuous along axis 0.

    `rotvec_from_matrix` keeps angles in [0, pi], so a rotation passing smoothly through pi
    flips its axis and jumps by up to 2 pi. Here each frame's quaternion takes the sign that
    agrees with the previous frame's, and the angle ``2 atan2(|v|, w)`` then runs on through
    pi (up to 2 pi). Where the rotation itself jumps by more than `ROTATION_JUMP_RAD` in one
    frame (a glitch in the data, which no representation can make continuous), the sequence
    restarts from the principal vector, so it never stays on the far branch for good.
    matrices: (T, ..., 3, 3) -> (T, ..., 3); frame 0 has its angle in [0, pi].
    """
    q = quat_from_matrix(matrices)
    for t in range(1, len(q)):
        dot = np.sum(q[t] * q[t - 1], axis=-1)
        jump = np.abs(dot) < _JUMP_COS
        q[t] *= np.where((dot < 0) & ~jump, -1.0, 1.0)[..., None]
    v = q[..., 1:]
    norm = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(norm, q[..., 0])
    small = norm < 1e-12
    scale = np.where(small, 2.0 / np.where(q[..., 0] == 0, 1.0, q[..., 0]),
                     angle / np.where(small, 1.0, norm))
    return v * scale[..., None]


def inverse_right_jacobian(rotvec: np.ndarray) -> np.ndarray:
    """Inverse of `right_jacobian`: ``log(exp(w) @ exp(d)) ~= w + inverse_right_jacobian(w) @ d``
    for small d. rotvec: (..., 3) with angle < 2 pi -> (..., 3, 3)."""
    rotvec = np.asarray(rotvec, dtype=float)
    theta = np.linalg.norm(rotvec, axis=-1)
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    c = np.where(small, 1.0 / 12.0 + t * 0.0 + theta**2 / 720.0,
                 1.0 / (t * t) - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t)))
    k = skew(rotvec)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + 0.5 * k + c[..., None, None] * (k @ k)
