"""Marker offsets measured on the performer: a subject calibration from frames of the rest pose.

A marker set gives each marker's offset on its bone for a nominal body. Worn markers sit a
centimetre or two away from those offsets, and the solver then bends the body to meet them.
`calibrate_marker_offsets` measures each marker's offset from frames where the performer
stands in the skeleton's rest pose.

Standing still is not standing exactly in the rest pose: an arm held 5 degrees low moves a
wrist marker 5 cm. So the fit is a MAP estimate of both, over the mean of the frames:

* the pose: the root's position and rotation (free), and every joint's local rotation
  ``rot_local[j] = exp(w_j)`` about the rest pose, with a Gaussian prior of
  ``sigma_rotation_rad`` per axis;
* each marker's offset ``offset_m + d_m`` in its joint's frame, with a Gaussian prior of
  ``sigma_offset_m`` per axis on ``d_m``;
* the observed marker means, with ``sigma_marker_m`` per axis.

Markers on one bone that all sit off in the same way are taken as a turned bone; what is
left for each marker is its own offset. Damped Gauss-Newton on the dense normal equations (a
few hundred unknowns), analytic Jacobians (`solver.kinematics.point_jacobian`), started from
the rest pose placed on the markers by Kabsch. Markers never seen keep their offsets.

The fit over motion, which needs no rest pose, is `solver.motion_calibration`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.kinematics import ancestor_mask, forward_kinematics, point_jacobian, points_world
from solver.rigid import MIN_ALIGNMENT_POINTS, kabsch
from solver.rotations import matrix_from_rotvec, rotvec_from_matrix
from solver.skeleton import Skeleton

__all__ = ["CalibrationSettings", "MarkerCalibration", "calibrate_marker_offsets",
           "damped_gauss_newton"]


@dataclass(frozen=True)
class CalibrationSettings:
    """sigma_marker_m : noise of a marker's mean position over the frames, per axis
    sigma_offset_m : how far a worn marker may sit from the marker set's offset, per axis
    sigma_rotation_rad : how far each joint may be from the rest pose, per axis
    max_iterations, tolerance : Gauss-Newton stops when a step lowers the cost by less than
        this fraction
    """

    sigma_marker_m: float = 0.003
    sigma_offset_m: float = 0.02
    sigma_rotation_rad: float = np.radians(5.0)
    max_iterations: int = 30
    tolerance: float = 1e-9

    def __post_init__(self):
        if not (self.sigma_marker_m > 0 and self.sigma_offset_m > 0
                and self.sigma_rotation_rad > 0):
            raise ValueError("calibration sigmas must be positive")
        if self.max_iterations < 1:
            raise ValueError("max_iterations must be at least 1")


@dataclass(frozen=True, eq=False)
class MarkerCalibration:
    """offsets_m : (M, 3) each marker in its joint's frame, metres (the marker set's where
        ``seen`` is False)
    seen : (M,) bool, markers observed in at least one frame
    rot_local : (J, 3, 3) the fitted standing pose; root_pos_m : (3,) its root position
    residual_m : (M,) distance from each seen marker's mean to the fitted marker (NaN unseen)
    shift_m : (M,) how far each offset moved from the marker set's
    iterations : Gauss-Newton steps taken
    """

    offsets_m: np.ndarray
    seen: np.ndarray
    rot_local: np.ndarray
    root_pos_m: np.ndarray
    residual_m: np.ndarray
    shift_m: np.ndarray
    iterations: int


def _pose(skeleton: Skeleton, root_pos: np.ndarray, rotvecs: np.ndarray):
    rot_local = matrix_from_rotvec(rotvecs)
    pos_local = skeleton.offsets_m.copy()
    pos_local[0] = root_pos
    return rot_local, pos_local


def damped_gauss_newton(state, cost, linearised, trial, max_iterations: int,
                         tolerance: float, damping: float):
    """Levenberg-Marquardt over an opaque ``state``: ``linearised(state)`` gives a function of
    the damping that returns a step, ``trial(state, step)`` the state after it, and
    ``cost(state)`` its objective. A step is kept only if the cost does not rise; a refused
    one is tried again with ten times the damping (up to 1e6), a kept one lowers it tenfold.
    Stops when a step lowers the cost by less than ``tolerance`` of it, or when none lowers
    it. Returns the state, the number of iterations and the last damping."""
    current, iterations = cost(state), 0
    for iterations in range(1, max_iterations + 1):
        solve = linearised(state)
        while True:
            new = trial(state, solve(damping))
            new_cost = cost(new)
            if new_cost <= current or damping > 1e6:
                break
            damping *= 10.0
        if new_cost > current:
            break
        gain = (current - new_cost) / max(current, 1e-300)
        state, current, damping = new, new_cost, max(damping / 10.0, 1e-9)
        if gain < tolerance:
            break
    return state, iterations, damping


def calibrate_marker_offsets(skeleton: Skeleton, joints: np.ndarray, offsets_m: np.ndarray,
                             frames_world_m: np.ndarray,
                             settings: CalibrationSettings = CalibrationSettings()
                             ) -> MarkerCalibration:
    """Each marker's offset measured on frames of the rest pose (module docstring).

    joints : (M,) the joint each marker rides on; offsets_m : (M, 3) the marker set's offsets
    frames_world_m : (F, M, 3) or (M, 3) observed markers, world metres, NaN where unseen
    ValueError when fewer than `solver.rigid.MIN_ALIGNMENT_POINTS` markers are seen.
    """
    joints = np.asarray(joints, dtype=np.int64)
    nominal = np.asarray(offsets_m, dtype=float)
    frames = np.asarray(frames_world_m, dtype=float).reshape(-1, len(joints), 3)
    seen = ~np.all(np.isnan(frames[..., 0]), axis=0)
    if seen.sum() < MIN_ALIGNMENT_POINTS:
        raise ValueError(f"{int(seen.sum())} markers seen; a calibration needs at least "
                         f"{MIN_ALIGNMENT_POINTS}")
    with np.errstate(invalid="ignore"):
        target = np.nanmean(frames[:, seen], axis=0)                   # (S, 3)
    j_count, s_joints = skeleton.num_joints, joints[seen]
    s_count = len(s_joints)

    # Start: the rest pose, turned and moved onto the markers.
    rest_rot, rest_pos = forward_kinematics(skeleton.parents, np.broadcast_to(
        np.eye(3), (j_count, 3, 3)), skeleton.offsets_m)
    rest_markers = points_world(rest_rot, rest_pos, s_joints, nominal[seen])
    turn, move = kabsch(rest_markers, target)
    rotvecs = np.zeros((j_count, 3))
    rotvecs[0] = rotvec_from_matrix(turn @ rest_rot[0])
    root_pos = turn @ rest_pos[0] + move
    shift = np.zeros((s_count, 3))

    ancestors = ancestor_mask(skeleton.parents)
    n_rot, n_all = 3 * j_count, 3 + 3 * j_count + 3 * s_count
    prior = np.zeros(n_all)
    prior[3 + 3:3 + n_rot] = 1.0 / settings.sigma_rotation_rad ** 2  # not the root's
    prior[3 + n_rot:] = 1.0 / settings.sigma_offset_m ** 2
    w_marker = 1.0 / settings.sigma_marker_m ** 2

    def evaluated(root, rv, d):
        """(root, rotation vectors, offset changes, marker errors, world rotations and
        positions, fitted markers) of a state."""
        rot_l, pos_l = _pose(skeleton, root, rv)
        rot_w, pos_w = forward_kinematics(skeleton.parents, rot_l, pos_l)
        markers = points_world(rot_w, pos_w, s_joints, nominal[seen] + d)
        return root, rv, d, markers - target, rot_w, pos_w, markers

    def cost(state):
        _, rv, d, err = state[:4]
        return (w_marker * np.sum(err ** 2) + np.sum(prior[6:3 + n_rot] * rv[1:].ravel() ** 2)
                + np.sum(prior[3 + n_rot:] * d.ravel() ** 2))

    def linearised(state):
        _, rv, d, err, rot_w, pos_w, markers = state
        jac = np.zeros((s_count, 3, n_all))
        jac[:, :, :3] = np.eye(3)
        # Local perturbations rot_local[j] @ exp(dw); near the rest pose dw ~ the change of w.
        jac[:, :, 3:3 + n_rot] = point_jacobian(rot_w, pos_w, ancestors, s_joints,
                                                markers).reshape(s_count, 3, n_rot)
        for b in range(3):          # d marker_s / d shift_s[b] = rot_world[joint_s][:, b]
            jac[np.arange(s_count), :, 3 + n_rot + 3 * np.arange(s_count) + b] = \
                rot_w[s_joints][:, :, b]
        jac = jac.reshape(3 * s_count, n_all)
        x = np.concatenate([np.zeros(3), rv.ravel(), d.ravel()])
        normal = w_marker * jac.T @ jac + np.diag(prior)
        gradient = w_marker * jac.T @ err.ravel() + prior * x
        return lambda damping: np.linalg.solve(
            normal + damping * np.diag(np.diag(normal) + 1.0), -gradient)

    def trial(state, step):
        root, rv, d = state[:3]
        return evaluated(root + step[:3], rotvec_from_matrix(
            matrix_from_rotvec(rv) @ matrix_from_rotvec(step[3:3 + n_rot].reshape(j_count, 3))),
            d + step[3 + n_rot:].reshape(s_count, 3))

    state, iterations, _ = damped_gauss_newton(
        evaluated(root_pos, rotvecs, shift), cost, linearised, trial, settings.max_iterations,
        settings.tolerance, 1e-6)
    root_pos, rotvecs, shift, err = state[:4]

    offsets = nominal.copy()
    offsets[seen] = nominal[seen] + shift
    residual = np.full(len(joints), np.nan)
    residual[seen] = np.linalg.norm(err, axis=1)
    rot_local, _ = _pose(skeleton, root_pos, rotvecs)
    for name, value in (("offsets", offsets), ("residual", residual), ("rot", rot_local)):
        value.setflags(write=False)
    return MarkerCalibration(offsets, seen, rot_local, root_pos,
                             residual, np.linalg.norm(offsets - nominal, axis=1), iterations)
