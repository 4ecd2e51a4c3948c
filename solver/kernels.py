"""Compiled loops (numba) for the small per-joint arithmetic the solvers repeat every
iteration: Rodrigues' formula, the posed local rotations, the joint chain of forward
kinematics and the markers' 3-D Gaussian density.

Numpy spends microseconds per call on arrays of a few 3x3 matrices, so a 31-joint frame's
kinematics cost ~0.6 ms of array overhead as vectorised numpy; these loops do the same
arithmetic in a few microseconds (BENCHMARKS.md, "The per-frame update"). They take flat,
contiguous float64 arrays; their callers keep the batched ``...`` interfaces
(`solver.rotations.matrix_from_rotvec`, `solver.pose.local_rotations`,
`solver.kinematics.forward_kinematics`, `solver.marker_noise.inlier_probability`). Compiled
on first use and cached beside this file (`warm_up` loads them ahead of a live take).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Below this angle (rad) Rodrigues' coefficients use their Taylor series.
SMALL_ANGLE_RAD = 1e-6


@njit(cache=True, nogil=True)
def _rodrigues_into(x: float, y: float, z: float, out: np.ndarray) -> None:
    """out (3, 3) = exp(skew((x, y, z))), radians."""
    t2 = x * x + y * y + z * z
    t = np.sqrt(t2)
    if t < SMALL_ANGLE_RAD:
        a = 1.0 - t2 / 6.0
        b = 0.5 - t2 / 24.0
    else:
        a = np.sin(t) / t
        b = (1.0 - np.cos(t)) / t2
    # I + a K + b K K, K = skew((x, y, z)); K K = v v^T - t^2 I
    out[0, 0] = 1.0 + b * (x * x - t2)
    out[0, 1] = -a * z + b * x * y
    out[0, 2] = a * y + b * x * z
    out[1, 0] = a * z + b * x * y
    out[1, 1] = 1.0 + b * (y * y - t2)
    out[1, 2] = -a * x + b * y * z
    out[2, 0] = -a * y + b * x * z
    out[2, 1] = a * x + b * y * z
    out[2, 2] = 1.0 + b * (z * z - t2)


@njit(cache=True, nogil=True)
def rodrigues(rotvec: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors (rad) -> (N, 3, 3) rotation matrices."""
    out = np.empty((rotvec.shape[0], 3, 3))
    for i in range(rotvec.shape[0]):
        _rodrigues_into(rotvec[i, 0], rotvec[i, 1], rotvec[i, 2], out[i])
    return out


@njit(cache=True, nogil=True)
def joint_chain(parents: np.ndarray, rot_local: np.ndarray, pos_local: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics of N poses: parents (J,) int64 (-1 for joint 0, each parent before
    its children), rot_local (N, J, 3, 3), pos_local (N, J, 3) -> rot_world (N, J, 3, 3),
    pos_world (N, J, 3)."""
    n, num_joints = rot_local.shape[0], rot_local.shape[1]
    rot_world = np.empty((n, num_joints, 3, 3))
    pos_world = np.empty((n, num_joints, 3))
    for f in range(n):
        for a in range(3):
            pos_world[f, 0, a] = pos_local[f, 0, a]
            for b in range(3):
                rot_world[f, 0, a, b] = rot_local[f, 0, a, b]
        for j in range(1, num_joints):
            p = parents[j]
            for a in range(3):
                acc = pos_world[f, p, a]
                for c in range(3):
                    acc += rot_world[f, p, a, c] * pos_local[f, j, c]
                pos_world[f, j, a] = acc
                for b in range(3):
                    s = 0.0
                    for c in range(3):
                        s += rot_world[f, p, a, c] * rot_local[f, j, c, b]
                    rot_world[f, j, a, b] = s
    return rot_world, pos_world


@njit(cache=True, nogil=True)
def _product_3x3(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = a @ b for 3x3 matrices, in place (no BLAS call, no allocation)."""
    for r in range(3):
        for c in range(3):
            out[r, c] = a[r, 0] * b[0, c] + a[r, 1] * b[1, c] + a[r, 2] * b[2, c]


@njit(cache=True, nogil=True)
def posed_rotations(reference: np.ndarray, root: int, up_axis: int, heading_rad: np.ndarray,
                    joints: np.ndarray, features: np.ndarray) -> np.ndarray:
    """Local joint rotations (N, J, 3, 3) of N poses (`solver.pose.local_rotations`): every
    joint at its reference (J, 3, 3), but the body root ``root`` at ``yaw(heading_rad[n]) @
    exp(tilt)`` (yaw about axis ``up_axis``; the tilt's two components, about the other two
    axes in order, are ``features[n, :2]``) and each of ``joints`` (K,) at ``reference[j] @
    exp(features[n, 2 + 3k: 5 + 3k])``; heading_rad (N,), features (N, 2 + 3K), rad."""
    n, num_joints = heading_rad.shape[0], reference.shape[0]
    out = np.empty((n, num_joints, 3, 3))
    yaw, exp, tilt = np.zeros((3, 3)), np.empty((3, 3)), np.zeros(3)
    j_ax, k_ax = (up_axis + 1) % 3, (up_axis + 2) % 3
    first, second = min(j_ax, k_ax), max(j_ax, k_ax)
    for f in range(n):
        out[f] = reference
        c, s = np.cos(heading_rad[f]), np.sin(heading_rad[f])
        yaw[up_axis, up_axis] = 1.0
        yaw[j_ax, j_ax] = c
        yaw[k_ax, k_ax] = c
        yaw[j_ax, k_ax] = -s
        yaw[k_ax, j_ax] = s
        tilt[first], tilt[second] = features[f, 0], features[f, 1]
        _rodrigues_into(tilt[0], tilt[1], tilt[2], exp)
        _product_3x3(yaw, exp, out[f, root])
        for k in range(joints.shape[0]):
            i = 2 + 3 * k
            _rodrigues_into(features[f, i], features[f, i + 1], features[f, i + 2], exp)
            _product_3x3(reference[joints[k]], exp, out[f, joints[k]])
    return out


@njit(cache=True, nogil=True)
def gaussian_log_density_3d(error: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """(N,) log N(error[i]; 0, covariance[i]) of 3-vectors (N, 3) under positive-definite
    covariances (N, 3, 3), by a closed-form 3x3 Cholesky factorisation."""
    n = error.shape[0]
    out = np.empty(n)
    log_two_pi = np.log(2.0 * np.pi)
    for i in range(n):
        c = covariance[i]
        l00 = np.sqrt(c[0, 0])
        l10 = c[1, 0] / l00
        l20 = c[2, 0] / l00
        l11 = np.sqrt(c[1, 1] - l10 * l10)
        l21 = (c[2, 1] - l20 * l10) / l11
        l22 = np.sqrt(c[2, 2] - l20 * l20 - l21 * l21)
        w0 = error[i, 0] / l00
        w1 = (error[i, 1] - l10 * w0) / l11
        w2 = (error[i, 2] - l20 * w0 - l21 * w1) / l22
        out[i] = -0.5 * (w0 * w0 + w1 * w1 + w2 * w2 + 3.0 * log_two_pi) - np.log(
            l00 * l11 * l22)
    return out


def warm_up() -> None:
    """Run every kernel once on tiny inputs: the first call in a process loads the compiled
    code (and numba's runtime, ~1 s), which a live take's first frame should not wait for."""
    rodrigues(np.zeros((1, 3)))
    joint_chain(np.array([-1, 0], dtype=np.int64), np.zeros((1, 2, 3, 3)), np.zeros((1, 2, 3)))
    posed_rotations(np.zeros((2, 3, 3)), 0, 1, np.zeros(1), np.array([1], dtype=np.int64),
                    np.zeros((1, 5)))
    gaussian_log_density_3d(np.zeros((1, 3)), np.eye(3)[None].copy())
