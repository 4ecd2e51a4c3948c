"""Marker offsets measured over any motion, with the poses (and optionally the bones).

`calibrate_offsets_over_motion` needs no rest pose: it fits the offsets jointly with the poses
of up to `MAX_MOTION_FRAMES` frames of any motion, started from a pose per frame (the live
solver's), the poses' blocks eliminated per frame as in a bundle adjustment. Markers tell an
offset only up to a turn that the joint's own turn undoes (a bone's twist, a head's whole
turn); the offset prior holds those, and each offset's posterior scale says how much the
markers told (`MotionCalibration.under_determined`). With ``fit_bones`` it fits the bones'
lengths too, from a generic skeleton (`BODY_SIZE_SIGMA`, `BONE_SCALE_SIGMA`); a `PosePrior`
(`pose_prior_from_model`) can add the model's pose density to the poses' hold (measured
worse than the hold alone, BENCHMARKS.md issue 18 session 12, so not the default).

The rest-pose calibration it shares its settings and optimiser with is
`solver.marker_calibration`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from solver.kinematics import ancestor_mask, forward_kinematics, point_jacobian, points_world
from solver.marker_calibration import CalibrationSettings, damped_gauss_newton
from solver.pose import NUM_TILT
from solver.rigid import MIN_ALIGNMENT_POINTS
from solver.rotations import (chordal_mean, geodesic_angle, inverse_right_jacobian,
                              matrix_from_rotvec, rotvec_from_matrix)
from solver.skeleton import Skeleton

__all__ = ["MotionCalibration", "calibrate_offsets_over_motion", "motion_frames", "PosePrior",
           "pose_prior_from_model", "pose_spread_rad", "ROTATION_SIGMA_RAD", "STILL_SPREAD_RAD",
           "MAX_MOTION_FRAMES"]

#: Most frames a calibration over motion fits (spread evenly over what it is given): enough
#: poses for every segment to turn, few enough for a few seconds' fit.
MAX_MOTION_FRAMES = 120
#: Each joint's rotation about its start pose (the live solver's), per axis and frame (rad):
#: what holds the turns few markers see near the poses the model's prior chose. Measured
#: with `runtime.cameras.calibrate_markers.fit_offsets_over_motion` (BENCHMARKS.md, issue
#: 18): on the real CMU takes, leave one marker out, 0.05-0.3 rad gave 0.55-0.85 cm, 1 rad
#: 1.16 / 2.29 cm and 10 rad (no hold) 2.70 cm; on virtual markers worn 2-4 cm off, joint
#: error 0.84 cm at 0.3 rad (4 rounds) against 1.90 cm at 0.1 rad (2 rounds).
ROTATION_SIGMA_RAD = 0.3
#: A marker's per-frame noise (m) before the fit has measured it (RMS of its residuals over
#: the residuals' degrees of freedom).
START_MARKER_SIGMA_M = 0.01
#: A fit over motion stops when a step lowers its cost by less than this fraction (its cost
#: sums thousands of residuals: 1e-6 of it is far below one marker's).
MOTION_TOLERANCE = 1e-6
#: How far a performer's bones are from a generic skeleton's (``--bones``), as relative
#: scales: each bone's is ``1 + size + own_b``, one size for the whole body and one more for
#: each bone, Gaussian with these standard deviations. Measured on the six subjects of
#: ``../shared/mocap/body/cmu31`` (log bone lengths about their means over the subjects): the
#: whole body's size spreads 8.4 %, each bone's after it 9 % (median; fingers 30-37 %); a
#: generic skeleton is one subject, so the difference of two is sqrt(2) times that.
BODY_SIZE_SIGMA = 0.12
BONE_SCALE_SIGMA = 0.13
#: Rounds of fitting, each at the marker noise the last one measured.
NOISE_ROUNDS = 2
#: An offset whose posterior scale is above this share of its prior's was measured mostly by
#: the prior: the markers leave it under-determined (one marker on a bone, for example).
UNDER_DETERMINED_SHARE = 0.5
#: Fitted frames whose marked joints turn less than this (`pose_spread_rad`) are a still
#: stretch: the fit over motion has little to tell the offsets from the poses by. Measured
#: (BENCHMARKS.md, issue 18, session 13): a second of the rest pose fitted over motion, 1 mm
#: of noise, spreads 3.8-4.7 degrees (the fit's own jitter; 44 held-out walks, 2.2-3.4 at
#: the median joint); the motions of ``../shared/mocap/body/cmu31`` 11-34 degrees, but for
#: one that barely moves but an arm (2.4); on 19 of the 44 still seconds the fit over motion
#: was worse than the marker set's offsets.
STILL_SPREAD_RAD = float(np.radians(7.0))


@dataclass(frozen=True, eq=False)
class PosePrior:
    """A Gaussian over the local rotations of some joints, learned from motion capture, that
    holds the poses of a fit over motion where the markers cannot (a bone's twist, the spine's
    chain): ``w_j = log(reference_j^T R_j)`` stacked over ``joints`` (3 n,) is Gaussian with
    ``mean_rad`` and ``precision`` (3 n, 3 n; 1/rad^2). `pose_prior_from_model` makes it."""

    joints: np.ndarray
    reference_rot: np.ndarray
    mean_rad: np.ndarray
    precision: np.ndarray

    def __post_init__(self):
        n = len(self.joints)
        if (np.shape(self.reference_rot) != (n, 3, 3) or np.shape(self.mean_rad) != (3 * n,)
                or np.shape(self.precision) != (3 * n, 3 * n)):
            raise ValueError("a pose prior's joints, reference, mean and precision disagree")


def pose_prior_from_model(model) -> PosePrior:
    """The pose density of a body model (`solver.model.StatisticalModel`) as a `PosePrior`
    over its modelled joints: its calibrated state mixture moment-matched to one Gaussian in
    the PCA's span, the variance the PCA left out (its mean per discarded direction, at the
    state density's temperature) across it, and the root's tilt marginalised out."""
    pca, calibration, layout = model.pca, model.calibration, model.layout
    mix = calibration.state_prior
    mean_x = mix.weights @ mix.means
    centred = mix.means - mean_x
    cov_x = np.einsum("k,kij->ij", mix.weights, mix.covariances) + np.einsum(
        "k,ki,kj->ij", mix.weights, centred, centred)
    basis = pca.basis
    left_out = pca.variances[basis.shape[1]:]
    perp = (calibration.state_temperature * float(left_out.mean()) if len(left_out)
            else 0.0)
    cov_y = basis @ cov_x @ basis.T + perp * (np.eye(len(basis)) - basis @ basis.T)
    mean_y = pca.mean + basis @ mean_x
    cov_w, mean_w = cov_y[NUM_TILT:, NUM_TILT:], mean_y[NUM_TILT:]
    joints = layout.modelled_joints
    return PosePrior(joints, layout.reference_rot[joints], mean_w, np.linalg.inv(cov_w))


@dataclass(frozen=True, eq=False)
class MotionCalibration:
    """offsets_m : (M, 3) each marker in its joint's frame, metres (the marker set's where
        ``seen`` is False); offset_sigma_m : (M,) their posterior scale (root mean of the three
        axes' variances; NaN unseen)
    seen : (M,) markers observed in at least one fitted frame
    residual_m : (M,) each marker's median distance to its fitted position over the frames
    shift_m : (M,) how far each offset moved from the marker set's
    under_determined : (M,) offsets the markers leave mostly to the prior
        (`UNDER_DETERMINED_SHARE`)
    marker_sigma_m : the markers' measured noise per axis (residuals' sum of squares over
        their count less the unknowns)
    frames : the frames fitted; iterations : Gauss-Newton steps taken over all rounds
    rot_local : (F, J, 3, 3), root_pos_m : (F, 3) the fitted poses
    bone_scale : (J,) each joint's offset from its parent, as a multiple of the skeleton's (1
        where not fitted); bone_scale_sigma : (J,) their posterior scale (NaN not fitted)
    pose_spread_rad : how much the fitted frames move (`pose_spread_rad`); below
        `STILL_SPREAD_RAD` the stretch was still
    """

    offsets_m: np.ndarray
    offset_sigma_m: np.ndarray
    seen: np.ndarray
    residual_m: np.ndarray
    shift_m: np.ndarray
    under_determined: np.ndarray
    marker_sigma_m: float
    frames: np.ndarray
    iterations: int
    rot_local: np.ndarray
    root_pos_m: np.ndarray
    bone_scale: np.ndarray
    bone_scale_sigma: np.ndarray
    pose_spread_rad: float

    @property
    def still(self) -> bool:
        """The fitted frames hardly moved (`STILL_SPREAD_RAD`)."""
        return self.pose_spread_rad < STILL_SPREAD_RAD

    def skeleton(self, skeleton: Skeleton) -> Skeleton:
        """``skeleton`` with its bones at the fitted lengths."""
        return replace(skeleton, offsets_m=skeleton.offsets_m * self.bone_scale[:, None])


def pose_spread_rad(rot_local: np.ndarray, joints: np.ndarray) -> float:
    """How much poses move: each of ``joints``' RMS angle (rad) from its chordal mean over
    the frames of ``rot_local`` (F, J, 3, 3), its 90th percentile over the joints (a stretch
    in which most joints move)."""
    turns = np.asarray(rot_local)[:, np.asarray(joints, dtype=np.int64)]      # (F, n, 3, 3)
    mean = chordal_mean(turns, axis=0)
    angle = geodesic_angle(turns, mean[None])
    return float(np.percentile(np.sqrt(np.mean(angle ** 2, axis=0)), 90))


def motion_frames(num_frames: int, cap: int = MAX_MOTION_FRAMES) -> np.ndarray:
    """At most ``cap`` frame indices spread evenly over ``num_frames``."""
    return np.unique(np.round(np.linspace(0, num_frames - 1, min(num_frames, cap))).astype(int))


def _pose_prior_terms(pose_prior: PosePrior | None, active: np.ndarray, f_count: int):
    """A function of the frames' local rotations (F, J, 3, 3) that gives the pose prior's
    cost (its negative log-density, doubled, summed over frames) and, over the rotation
    parameters of the ``active`` joints (F, 3 A), its Gauss-Newton block (F, 3 A, 3 A) and
    gradient (F, 3 A); zeros without a prior."""
    n_rot = 3 * len(active)
    if pose_prior is None:
        zero_block, zero_grad = np.zeros((f_count, n_rot, n_rot)), np.zeros((f_count, n_rot))
        return lambda rot: (0.0, zero_block, zero_grad)
    column = {int(j): i for i, j in enumerate(active)}
    moving = [i for i, j in enumerate(pose_prior.joints) if int(j) in column]   # prior rows
    rows = np.array([3 * i + k for i in moving for k in range(3)], dtype=int)
    cols = np.array([3 * column[int(pose_prior.joints[i])] + k for i in moving
                     for k in range(3)], dtype=int)
    sub = pose_prior.precision[np.ix_(rows, rows)]
    reference_t = np.swapaxes(pose_prior.reference_rot, -1, -2)

    def terms(rot):
        w = rotvec_from_matrix(reference_t @ rot[:, pose_prior.joints])        # (F, n, 3)
        r = w.reshape(f_count, -1) - pose_prior.mean_rad
        pr = r @ pose_prior.precision                                        # (F, 3 n)
        # d w_j / d(local perturbation of R_j) = J_r^-1(w_j), block-diagonal
        jinv = inverse_right_jacobian(w[:, moving])                          # (F, m, 3, 3)
        grad = np.zeros((f_count, n_rot))
        grad[:, cols] = np.einsum("fmij,fmi->fmj", jinv,
                                  pr[:, rows].reshape(f_count, -1, 3)).reshape(f_count, -1)
        m = len(moving)
        p4 = sub.reshape(m, 3, m, 3)
        block = np.einsum("faij,aibk,fbkl->fajbl", jinv, p4, jinv,
                          optimize=True).reshape(f_count, 3 * m, 3 * m)
        full = np.zeros((f_count, n_rot, n_rot))
        full[:, cols[:, None], cols[None, :]] = block
        return float(np.sum(pr * r)), full, grad
    return terms


def calibrate_offsets_over_motion(skeleton: Skeleton, joints: np.ndarray, offsets_m: np.ndarray,
                                  frames_world_m: np.ndarray, start_rot_local: np.ndarray,
                                  start_root_pos_m: np.ndarray,
                                  settings: CalibrationSettings = CalibrationSettings(),
                                  rotation_sigma_rad: float = ROTATION_SIGMA_RAD,
                                  pose_prior: PosePrior | None = None,
                                  fit_bones: bool = False,
                                  bone_scale_sigma: float = BONE_SCALE_SIGMA,
                                  body_size_sigma: float = BODY_SIZE_SIGMA
                                  ) -> MotionCalibration:
    """Each marker's offset fitted jointly with the poses of many frames of any motion.

    A bundle adjustment: the unknowns are every fitted frame's root position and the local
    rotations of the joints that carry a marker or have one below them, and every seen
    marker's offset change ``d_m`` (Gaussian prior ``settings.sigma_offset_m`` per axis); the
    markers are Gaussian with the noise scale the fit measures (RMS residual, `NOISE_ROUNDS`
    rounds from `START_MARKER_SIGMA_M`); each rotation has a Gaussian prior about its start
    (``rotation_sigma_rad``, `ROTATION_SIGMA_RAD`), and with a ``pose_prior`` the poses'
    learned density too. With ``fit_bones``, every bone that moves a marker gets a length
    scale as well, ``1 + size + own_b``: the body's size and the bone's own, Gaussian about 0
    with ``body_size_sigma`` and ``bone_scale_sigma`` (`BODY_SIZE_SIGMA`,
    `BONE_SCALE_SIGMA`).
    Damped Gauss-Newton; each frame's pose block is eliminated (the Schur complement onto the
    offsets and bone scales), so a step costs one small solve per frame and one of 3 M (+ B)
    unknowns. Their uncertainty is the inverse of that reduced matrix.

    frames_world_m : (T, M, 3) observed markers, NaN unseen; at most `MAX_MOTION_FRAMES` of
        them, spread evenly, are fitted
    start_rot_local : (T, J, 3, 3), start_root_pos_m : (T, 3) a pose per frame to start from
        (the live solver's, for example)
    ValueError when fewer than `solver.rigid.MIN_ALIGNMENT_POINTS` markers are seen, or
    when the markers' coordinates are not more than the unknowns (six markers on a body).
    """
    joints = np.asarray(joints, dtype=np.int64)
    nominal = np.asarray(offsets_m, dtype=float)
    pick = motion_frames(len(frames_world_m))
    obs = np.asarray(frames_world_m, dtype=float)[pick]
    seen = ~np.all(np.isnan(obs[..., 0]), axis=0)
    if seen.sum() < MIN_ALIGNMENT_POINTS:
        raise ValueError(f"{int(seen.sum())} markers seen; a calibration needs at least "
                         f"{MIN_ALIGNMENT_POINTS}")
    obs = obs[:, seen]
    observed = ~np.isnan(obs[..., 0])                                      # (F, S)
    obs = np.nan_to_num(obs)
    s_joints = joints[seen]
    s_count, f_count = len(s_joints), len(pick)
    ancestors = ancestor_mask(skeleton.parents)
    active = np.flatnonzero(ancestors[s_joints].any(axis=0))               # (A,)
    bone_length = np.linalg.norm(skeleton.offsets_m, axis=1)
    bones = active[(active > 0) & (bone_length[active] > 0)] if fit_bones else active[:0]
    bone_parents = skeleton.parents[bones]
    moves = ancestors[s_joints][:, bones].astype(float)                    # (S, B)
    # scale = 1 + size_map @ sizes, sizes = (the body's, each bone's own), (B + 1,)
    b_count = len(bones)
    size_map = (np.concatenate([np.ones((b_count, 1)), np.eye(b_count)], axis=1) if b_count
                else np.zeros((0, 0)))
    n_sizes = size_map.shape[1]
    g_count = 3 * s_count + n_sizes
    p_count = 3 + 3 * len(active)
    start_rot = np.asarray(start_rot_local, dtype=float)[pick]
    rot = start_rot.copy()
    root = np.asarray(start_root_pos_m, dtype=float)[pick].copy()
    shift = np.zeros((s_count, 3))
    off_info = 1.0 / settings.sigma_offset_m ** 2
    rot_info = 1.0 / rotation_sigma_rad ** 2
    size_info = np.concatenate([[1.0 / body_size_sigma ** 2],
                                np.full(b_count, 1.0 / bone_scale_sigma ** 2)])[:n_sizes]
    prior_terms = _pose_prior_terms(pose_prior, active, f_count)

    residual_count = 3 * int(observed.sum())
    unknown_count = f_count * p_count + g_count
    if residual_count <= unknown_count:
        raise ValueError(
            f"{s_count} markers on {len(active)} moving joints leave the poses under-determined "
            f"({residual_count} marker coordinates for {unknown_count} unknowns over "
            f"{f_count} frames): a calibration over motion needs several markers per segment")

    def evaluated(rot, root, shift, sizes):
        """(rotations, roots, offset changes, sizes (B + 1,), marker errors, world rotations
        and positions, fitted markers, turns from the start, pose prior terms) of a state."""
        offsets = skeleton.offsets_m.copy()
        offsets[bones] *= 1.0 + (size_map @ sizes)[:, None]
        pos_local = np.broadcast_to(offsets, (f_count,) + offsets.shape).copy()
        pos_local[:, 0] = root
        rot_w, pos_w = forward_kinematics(skeleton.parents, rot, pos_local)
        points = points_world(rot_w, pos_w, s_joints, nominal[seen] + shift)
        turn = rotvec_from_matrix(np.swapaxes(start_rot[:, active], -1, -2) @ rot[:, active])
        return (rot, root, shift, sizes, points - obs, rot_w, pos_w, points, turn,
                prior_terms(rot))

    def normal_blocks(rot_w, pos_w, points, err, turn, prior, shift, sizes, w):
        """Per frame the pose block A (F, P, P) and gradient (F, P), the pose-global block B
        (F, P, G); the globals' (offsets', then sizes') block C (G, G) and gradient (G,)."""
        root_w = np.sqrt(w)[..., None, None]                              # (F, S, 1, 1)
        jp = np.empty((f_count, s_count, 3, p_count))
        jp[..., :3] = np.eye(3)
        jp[..., 3:] = point_jacobian(rot_w, pos_w, ancestors, s_joints, points
                                     )[..., active, :].reshape(f_count, s_count, 3, -1)
        jw = (root_w * jp).reshape(f_count, 3 * s_count, p_count)
        jw_t = np.swapaxes(jw, 1, 2)
        a = jw_t @ jw
        a[:, 3:, 3:] += rot_info * np.eye(p_count - 3)
        g_p = (jw_t @ (root_w[..., 0] * err).reshape(f_count, -1, 1))[..., 0]
        g_p[:, 3:] += rot_info * turn.reshape(f_count, -1)
        a[:, 3:, 3:] += prior[1]
        g_p[:, 3:] += prior[2]
        r_marker = root_w * rot_w[:, s_joints]                            # (F, S, 3, 3)
        jw4 = jw.reshape(f_count, s_count, 3, p_count)
        err_w = root_w[..., 0] * err
        b_d = np.einsum("fsap,fsab->fpsb", jw4, r_marker, optimize=True
                        ).reshape(f_count, p_count, -1)
        c = np.diag(np.concatenate([np.repeat(w.sum(axis=0), 3) + off_info,
                                    size_info]))
        g_d = (np.einsum("fsab,fsa->sb", r_marker, err_w) + off_info * shift).ravel()
        if not b_count:
            return a, g_p, b_d, c, g_d
        # d marker_s / d scale_b = rot_world[parent_b] @ offset_b, for the markers below b
        along = np.einsum("fbij,bj->fbi", rot_w[:, bone_parents], skeleton.offsets_m[bones])
        js = root_w * (moves[None, :, None, :] * np.swapaxes(along, 1, 2)[:, None]) @ size_map
        b_s = np.einsum("fsap,fsab->fpb", jw4, js, optimize=True)
        c[:3 * s_count, 3 * s_count:] = np.einsum("fsab,fsac->sbc", r_marker, js,
                                                  optimize=True).reshape(3 * s_count, -1)
        c[3 * s_count:, :3 * s_count] = c[:3 * s_count, 3 * s_count:].T
        c[3 * s_count:, 3 * s_count:] += np.einsum("fsai,fsaj->ij", js, js, optimize=True)
        g_s = np.einsum("fsab,fsa->b", js, err_w) + size_info * sizes
        return (a, g_p, np.concatenate([b_d, b_s], axis=2), c,
                np.concatenate([g_d, g_s]))

    def trial(state, step_p_and_g):
        rot, root, shift, sizes = state[:4]
        step_p, step_g = step_p_and_g
        new_rot = rot.copy()
        new_rot[:, active] = rot[:, active] @ matrix_from_rotvec(
            step_p[:, 3:].reshape(f_count, -1, 3))
        return evaluated(new_rot, root + step_p[:, :3],
                         shift + step_g[:3 * s_count].reshape(s_count, 3),
                         sizes + step_g[3 * s_count:])

    sigma_m, iterations = START_MARKER_SIGMA_M, 0
    state = evaluated(rot, root, shift, np.zeros(n_sizes))
    for _ in range(NOISE_ROUNDS):
        w = observed / sigma_m ** 2                                         # (F, S)

        def cost(state, w=w):
            _, _, shift, sizes, err, _, _, _, turn, prior = state
            return (np.sum(w[..., None] * err ** 2) + rot_info * np.sum(turn ** 2)
                    + off_info * np.sum(shift ** 2) + np.sum(size_info * sizes ** 2)
                    + prior[0])

        def linearised(state, w=w):
            _, _, shift, sizes, err, rot_w, pos_w, points, turn, prior = state
            a, g_p, b, c, g_g = normal_blocks(rot_w, pos_w, points, err, turn, prior, shift,
                                              sizes, w)

            def solve(damping):
                a_damped = a + damping * (np.diagonal(a, axis1=1, axis2=2)[..., None] + 1.0
                                          ) * np.eye(p_count)
                solved = np.linalg.solve(a_damped, np.concatenate([b, g_p[..., None]], axis=2))
                ainv_b, ainv_g = solved[..., :-1], solved[..., -1]
                reduced = c + damping * np.diag(np.diagonal(c) + 1.0) - np.einsum(
                    "fpi,fpj->ij", b, ainv_b)
                step_g = np.linalg.solve(reduced, -(g_g - np.einsum("fpi,fp->i", b, ainv_g)))
                return -ainv_g - ainv_b @ step_g, step_g
            return solve

        state, taken, _ = damped_gauss_newton(state, cost, linearised, trial,
                                               settings.max_iterations, MOTION_TOLERANCE, 1e-4)
        iterations += taken
        err = state[4]
        sq = np.sum(err ** 2, axis=-1)[observed]
        sigma_m = float(np.sqrt(sq.sum() / (residual_count - unknown_count)))
    rot, root, shift, sizes, err, rot_w, pos_w, points, turn, prior = state

    # The globals' posterior covariance: the reduced matrix at the measured noise, undamped.
    w = observed / sigma_m ** 2
    a, _, b, c, _ = normal_blocks(rot_w, pos_w, points, err, turn, prior, shift, sizes, w)
    reduced = c - np.einsum("fpi,fpj->ij", b, np.linalg.solve(a, b))
    cov = np.linalg.inv(reduced)
    sigma = np.sqrt(np.diagonal(cov)[:3 * s_count].reshape(s_count, 3).mean(axis=1))
    cov_sizes = cov[3 * s_count:, 3 * s_count:]
    bone_scale, bone_scale_sd = np.ones(skeleton.num_joints), np.full(skeleton.num_joints,
                                                                       np.nan)
    bone_scale[bones] = 1.0 + size_map @ sizes
    bone_scale_sd[bones] = np.sqrt(np.einsum("bi,ij,bj->b", size_map, cov_sizes, size_map))

    m_count = len(joints)
    offsets = nominal.copy()
    offsets[seen] = nominal[seen] + shift
    out_sigma = np.full(m_count, np.nan)
    out_sigma[seen] = sigma
    residual = np.full(m_count, np.nan)
    dist = np.where(observed, np.linalg.norm(err, axis=-1), np.nan)
    with np.errstate(invalid="ignore"):
        residual[seen] = np.nanmedian(np.where(observed.any(axis=0), dist, 0.0), axis=0)
    under = np.zeros(m_count, dtype=bool)
    under[seen] = sigma > UNDER_DETERMINED_SHARE * settings.sigma_offset_m
    for value in (offsets, out_sigma, residual, under, bone_scale, bone_scale_sd):
        value.setflags(write=False)
    return MotionCalibration(offsets, out_sigma, seen, residual,
                             np.linalg.norm(offsets - nominal, axis=1), under, sigma_m, pick,
                             iterations, rot, root, bone_scale, bone_scale_sd,
                             pose_spread_rad(rot, np.setdiff1d(s_joints, [0])))
