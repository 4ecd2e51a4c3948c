"""The MAP objective (paper Eq. 9, 12-16) as residual groups with analytic Jacobians.

Unknowns, per frame t, ``v_t = [root_pos_world_m (3), heading_rad (1), x_t (dx)]``
(`FRAME_POS`, `FRAME_HEADING`, `frame_states`); the pose features are
``y_t = C x_t + D + offset_t``, where ``offset_t`` is a fixed displacement out of the PCA
subspace (`SynthesisSetup.feature_offsets`: the key frames' out-of-subspace parts,
interpolated) so that key frames can be met closely although PCA truncates them.

Terms (each a sum of squared residuals; every residual is multiplied by sqrt(weight)):

dynamics (Eq. 12-14)
    ``z_t = (x_t - mu) - sum_i A_i (x_{t-i} - mu)`` about the anchor state ``mu``. The controls
    are eliminated: for fixed mixture responsibilities ``r_k`` (evaluated at ``B^T z_t``), the
    Gaussian-mixture control prior is majorised by ``sum_k r_k |u - phi_k|^2_{Lambda_k^-1}``
    (Jensen's inequality: each step on the majoriser is a descent step on the mixture), and
    ``min_u alpha |z - B u|^2 + sum_k r_k |u - phi_k|^2`` is the quadratic
    ``alpha |B_perp^T z|^2 + |B^T z - s_bar|^2_M``, ``M = alpha (alpha I + Q)^-1 Q``,
    ``Q = sum_k r_k Lambda_k^-1``, ``s_bar = Q^-1 sum_k r_k Lambda_k^-1 phi_k``: one linear
    residual per frame whose Gauss-Newton block is exact. ``alpha = weight / sigma_perp^2``
    (with one component this is the exact marginal of z, covariance B Lambda B^T +
    sigma_perp^2 I). Frames before the motion are fixed history (padding with the first key,
    or the committed frames of the live window); without history the first m frames take the
    initial-state prior instead (majorised the same way).
root
    root acceleration, and departure from the velocity of the initial guess (the velocity
    implied by neighbouring keys), on root position and heading.
constraints (Eq. 9, 16)
    see `solver.constraints`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from solver.banded import ResidualGroups
from solver.constraints import ConstraintSet
from solver.gmm import GaussianMixture
from solver.model import StatisticalModel
from solver.point_layout import PointLayout, point_layout_jacobian
from solver.pose import (NUM_GLOBAL, NUM_TILT, PoseLayout, pose_orientation_jacobian,
                         pose_point_jacobian)
from solver.rotations import inverse_right_jacobian, rotvec_from_matrix

FRAME_POS = slice(0, 3)
FRAME_HEADING = 3


def frame_states(dx: int) -> slice:
    return slice(NUM_GLOBAL, NUM_GLOBAL + dx)


def frame_variables(pca, features) -> np.ndarray:
    """(T, n) frame variables of poses given as `solver.pose.PoseFeatures` (T frames): root
    position, heading and the PCA states of the features."""
    states = pca.states_from_features(features.y)
    v = np.zeros((len(states), NUM_GLOBAL + states.shape[1]))
    v[:, FRAME_POS], v[:, FRAME_HEADING] = features.root_pos_world_m, features.heading_rad
    v[:, frame_states(states.shape[1])] = states
    return v


@dataclass(frozen=True)
class PriorWeights:
    """Powers of the prior densities (1: the calibrated density as learned, 0: the term
    dropped, as the per-frame baselines do), and one hand-set weight.

    dynamics : the innovation density (`solver.calibration`)
    root_acceleration : the root's per-frame acceleration density
        (`root_acceleration_sqrt_precision`)
    root_velocity : per (m/frame)^2, pull to the initial guess's root velocity
    initial_state : the state density on the first m frames without history
    """

    dynamics: float = 1.0
    root_acceleration: float = 1.0
    root_velocity: float = 10.0
    initial_state: float = 1.0


@dataclass(frozen=True, eq=False)
class SynthesisSetup:
    """Everything fixed during one solve.

    layout : the model's pose layout on the output skeleton, or its `PointLayout`
    anchor_state : mu (dx,), the state the dynamics move about
    history_states : (m, dx) states of the frames before frame 0, or None
    feature_offsets : (T, dy) out-of-subspace displacement added to C x + D
    root_velocity_target : (T-1, 4) root position and heading velocity of the initial guess
    key_targets : the key frames as (root_pos_world_m (K, 3), heading_rad (K,), states
        (K, dx)), or None
    retarget_states : (T, dx) the retargeting source's states, or None
    """

    model: StatisticalModel
    layout: PoseLayout | PointLayout
    constraints: ConstraintSet
    anchor_state: np.ndarray
    history_states: np.ndarray | None
    feature_offsets: np.ndarray
    root_velocity_target: np.ndarray
    prior: PriorWeights = field(default_factory=PriorWeights)
    key_targets: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    retarget_states: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return self.constraints.num_frames

    @property
    def frame_size(self) -> int:
        return NUM_GLOBAL + self.model.num_states

    @property
    def bandwidth(self) -> int:
        """Frames a residual group spans, minus one: the dynamics' m, the root's 2."""
        return max(self.model.dynamics.order, 2)


def features(setup: SynthesisSetup, v: np.ndarray, frames: np.ndarray | None = None
             ) -> np.ndarray:
    """Pose features y of frame variables: v (T, n) for all frames, or v (G, n) holding the
    given frames (G,)."""
    offsets = setup.feature_offsets if frames is None else setup.feature_offsets[frames]
    return setup.model.pca.features_from_states(v[:, frame_states(setup.model.num_states)]) \
        + offsets


# --- prior ----------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Majoriser:
    """Mixture responsibilities frozen for one Gauss-Newton iteration: innovation (G, K) per
    dynamics frame, initial (m, K) per initial frame (None when there is history)."""

    innovation: np.ndarray
    initial: np.ndarray | None


def innovations(setup: SynthesisSetup, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames with a dynamics residual (G,), their frame indices t-m..t (G, m+1; negative =
    history) and innovations z (G, dx)."""
    dyn = setup.model.dynamics
    m, dx = dyn.order, setup.model.num_states
    states = v[:, frame_states(dx)] - setup.anchor_state
    if setup.history_states is not None:
        past, first = setup.history_states - setup.anchor_state, 0
    else:
        past, first = np.zeros((0, dx)), m
    full = np.concatenate([past, states])
    frames_t = np.arange(first, setup.num_frames)
    idx = frames_t[:, None] - np.arange(m, -1, -1)[None, :]
    at = idx + len(past)
    z = full[at[:, -1]] - sum(full[at[:, m - i]] @ dyn.transition[i - 1].T
                              for i in range(1, m + 1))
    return idx, z


def majoriser_at(setup: SynthesisSetup, v: np.ndarray) -> Majoriser:
    cal = setup.model.calibration
    _, z = innovations(setup, v)
    innovation = cal.innovation_prior.responsibilities(z)
    initial = None
    if setup.history_states is None:
        m = min(setup.model.dynamics.order, setup.num_frames)
        initial = cal.state_prior.responsibilities(v[:m, frame_states(setup.model.num_states)])
    return Majoriser(innovation, initial)


def dynamics_residuals(setup: SynthesisSetup, v: np.ndarray, major: Majoriser,
                       jacobians: bool = True) -> ResidualGroups:
    """The calibrated innovation density's negative log (majorised): ``whiten_g (z_g -
    centre_g)``; ``setup.prior.dynamics`` raises the density to that power (0: no term)."""
    model = setup.model
    dyn = model.dynamics
    m, dx = dyn.order, model.num_states
    idx, z = innovations(setup, v)
    g = len(idx)
    prior = model.calibration.innovation_prior
    if setup.prior.dynamics > 0:
        whiten, centre = mixture_whitening(prior, major.innovation, setup.prior.dynamics)
    else:
        whiten, centre = np.zeros((g, dx, dx)), np.zeros((g, dx))
    residuals = np.einsum("gab,gb->ga", whiten, z - centre)
    frames = np.where(idx >= 0, idx, -1)
    if not jacobians:
        return ResidualGroups(frames, residuals, np.zeros((g, dx, m + 1, 0)))
    jac = np.zeros((g, dx, m + 1, setup.frame_size))
    cols = frame_states(dx)
    jac[:, :, m, cols] = whiten
    for i in range(1, m + 1):
        jac[:, :, m - i, cols] = -whiten @ dyn.transition[i - 1]
    shared = prior.num_components == 1
    normal = None
    if not shared and setup.prior.dynamics > 0:
        normal = (setup.prior.dynamics * major.innovation, _lag_normals(prior, dyn.transition),
                  cols)
    return ResidualGroups(frames, residuals, jac, shared_jacobian=shared, normal_mixture=normal)


def _lag_normals(gmm: GaussianMixture, transition: np.ndarray) -> np.ndarray:
    """(K, m + 1, dx, m + 1, dx): ``L^T Sigma_k^-1 L`` for each component k, L = [-A_m ..
    -A_1, I] the innovation's map from the states of frames t-m..t. The majorised mixture's
    precision at responsibilities r is ``sum_k r_k Sigma_k^-1`` (`_majorised_mixture`), so
    the dynamics' Gauss-Newton matrix of a frame is ``sum_k r_k`` of these."""
    m, dx = len(transition), transition.shape[-1]
    lag = np.concatenate([-transition[::-1], np.eye(dx)[None]])          # (m + 1, dx, dx)
    lag = np.swapaxes(lag, 0, 1).reshape(dx, (m + 1) * dx)               # L
    out = lag.T @ gmm.precisions @ lag                                   # (K, (m+1) dx, .)
    return out.reshape(len(gmm.precisions), m + 1, dx, m + 1, dx)


def _majorised_mixture(gmm: GaussianMixture, resp: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """For responsibilities resp (G, K): precision P_g = sum_k r_k Sigma_k^-1 and centre
    c_g = P_g^-1 sum_k r_k Sigma_k^-1 mean_k, so that
    ``sum_k r_k |v - mean_k|^2_{Sigma_k^-1} = |v - c_g|^2_{P_g} + const``."""
    inv = gmm.precisions                                          # (K, d, d)
    precision = np.einsum("gk,kab->gab", resp, inv)
    weighted_mean = np.einsum("gk,kab,kb->ga", resp, inv, gmm.means)
    centre = np.linalg.solve(precision, weighted_mean[..., None])[..., 0]
    return precision, centre


def mixture_whitening(gmm: GaussianMixture, resp: np.ndarray, weight: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """A Gaussian-mixture prior majorised at responsibilities resp (G, K), weighted: the
    residual ``whiten_g @ (v - centre_g)``. Returns whiten (G, d, d), centre (G, d)."""
    precision, centre = _majorised_mixture(gmm, resp)
    return np.swapaxes(np.linalg.cholesky(weight * precision), -1, -2), centre


def initial_state_residuals(setup: SynthesisSetup, v: np.ndarray, major: Majoriser
                            ) -> ResidualGroups:
    """Initial-state prior on the first m frames, when there is no history."""
    model = setup.model
    dx = model.num_states
    m = min(model.dynamics.order, setup.num_frames)
    x = v[:m, frame_states(dx)]
    whiten, centre = mixture_whitening(model.calibration.state_prior, major.initial,
                                       setup.prior.initial_state)
    residuals = np.einsum("gab,gb->ga", whiten, x - centre)
    jac = np.zeros((m, dx, 1, setup.frame_size))
    jac[:, :, 0, frame_states(dx)] = whiten
    return ResidualGroups(np.arange(m)[:, None], residuals, jac)


#: The root's per-frame acceleration scale (m/frame^2 for x, y, z; rad/frame^2 for the
#: heading) of a model stored without one (before calibration): the weight 1e4 it had then.
DEFAULT_ROOT_ACCELERATION_SIGMA = np.full(NUM_GLOBAL, 0.01)


def root_acceleration_sqrt_precision(model: StatisticalModel, power: float) -> np.ndarray:
    """(4,) 1 / sigma of the root's per-frame acceleration (position, heading), the density
    raised to ``power``: learned (`Calibration.root_acceleration_sigma`), or
    `DEFAULT_ROOT_ACCELERATION_SIGMA` for a model without it."""
    sigma = model.calibration.root_acceleration_sigma
    sigma = DEFAULT_ROOT_ACCELERATION_SIGMA if sigma is None else np.asarray(sigma, float)
    return np.sqrt(power) / sigma


def root_residuals(setup: SynthesisSetup, v: np.ndarray) -> list[ResidualGroups]:
    """Root acceleration and velocity terms on [root position, heading]."""
    t_count, n = setup.num_frames, setup.frame_size
    root = v[:, :NUM_GLOBAL]
    out = []
    if t_count >= 3 and setup.prior.root_acceleration > 0:
        w = root_acceleration_sqrt_precision(setup.model, setup.prior.root_acceleration)
        g = t_count - 2
        res = w * (root[2:] - 2 * root[1:-1] + root[:-2])
        jac = np.zeros((g, NUM_GLOBAL, 3, n))
        for a, c in enumerate((1.0, -2.0, 1.0)):
            jac[:, :, a, :NUM_GLOBAL] = c * np.diag(w)
        out.append(ResidualGroups(np.arange(g)[:, None] + np.arange(3), res, jac))
    if t_count >= 2 and setup.prior.root_velocity > 0:
        w = np.sqrt(setup.prior.root_velocity)
        g = t_count - 1
        res = w * (root[1:] - root[:-1] - setup.root_velocity_target)
        jac = np.zeros((g, NUM_GLOBAL, 2, n))
        jac[:, :, 0, :NUM_GLOBAL] = -w * np.eye(NUM_GLOBAL)
        jac[:, :, 1, :NUM_GLOBAL] = w * np.eye(NUM_GLOBAL)
        out.append(ResidualGroups(np.arange(g)[:, None] + np.arange(2), res, jac))
    return out


# --- constraints ----------------------------------------------------------------------------

def _single_frame(frames: np.ndarray, residuals: np.ndarray, jac: np.ndarray) -> ResidualGroups:
    """Groups touching one frame each: jac (G, r, n)."""
    return ResidualGroups(np.asarray(frames)[:, None], residuals, jac[:, :, None, :])


def _state_jacobian(setup: SynthesisSetup, jac_q: np.ndarray) -> np.ndarray:
    """Chain d/dq (q = [root 3, heading 1, y dy]) to d/dv (v = [root, heading, x])."""
    basis = setup.model.pca.basis
    out = np.empty(jac_q.shape[:-1] + (setup.frame_size,))
    out[..., :NUM_GLOBAL] = jac_q[..., :NUM_GLOBAL]
    out[..., NUM_GLOBAL:] = jac_q[..., NUM_GLOBAL:] @ basis
    return out


def feature_residuals(setup: SynthesisSetup, v: np.ndarray, frames: np.ndarray,
                      dims: np.ndarray, targets: np.ndarray, weight: float) -> ResidualGroups:
    """``sqrt(w) (y_t[dims] - targets)`` at frames (G,), targets (G, len(dims)): linear."""
    y = features(setup, v[frames], frames)
    w = np.sqrt(weight)
    res = w * (y[:, dims] - targets)
    jac = np.zeros((len(frames), len(dims), setup.frame_size))
    jac[:, :, NUM_GLOBAL:] = w * setup.model.pca.basis[dims]
    return _single_frame(frames, res, jac)


def root_pose_residuals(setup: SynthesisSetup, v: np.ndarray, frames: np.ndarray,
                        root_pos: np.ndarray, heading: np.ndarray, weight: float
                        ) -> ResidualGroups:
    """Key frames' root position (m) and heading (rad)."""
    w = np.sqrt(weight)
    res = w * np.concatenate([v[frames, FRAME_POS] - root_pos,
                              (v[frames, FRAME_HEADING] - heading)[:, None]], axis=1)
    jac = np.zeros((len(frames), NUM_GLOBAL, setup.frame_size))
    jac[:, :, :NUM_GLOBAL] = w * np.eye(NUM_GLOBAL)
    return _single_frame(frames, res, jac)


def state_residuals(setup: SynthesisSetup, v: np.ndarray, frames: np.ndarray,
                    target_states: np.ndarray, weight: float) -> ResidualGroups:
    """``sqrt(w) (x_t - target)``: a full-pose target projected into the subspace (the part
    outside it is carried by the feature offsets)."""
    dx = setup.model.num_states
    w = np.sqrt(weight)
    res = w * (v[frames, frame_states(dx)] - target_states)
    jac = np.zeros((len(frames), dx, setup.frame_size))
    jac[:, :, frame_states(dx)] = w * np.eye(dx)
    return _single_frame(frames, res, jac)


@dataclass(frozen=True, eq=False)
class PointCache:
    """World positions (T, P, 3) and Jacobians (T, P, 3, n) of the points constraints use."""

    keys: dict
    points: np.ndarray
    jacobians: np.ndarray | None

    def index(self, joint: int, offset: np.ndarray) -> int:
        return self.keys[(int(joint), tuple(np.round(np.asarray(offset, float), 12)))]


def point_requests(constraints: ConstraintSet) -> list[tuple[int, tuple]]:
    """Every distinct (joint, offset) point the constraints evaluate."""
    keys = []
    def add(joint, offset):
        key = (int(joint), tuple(np.round(np.asarray(offset, float), 12)))
        if key not in keys:
            keys.append(key)
    for c in constraints.positions + constraints.projections + constraints.contacts:
        add(c.joint, c.offset_m)
    for c in constraints.distances:
        add(c.joint_a, c.offset_a_m)
        add(c.joint_b, c.offset_b_m)
    return keys


def point_cache(setup: SynthesisSetup, v: np.ndarray, requests, jacobians: bool
                ) -> PointCache:
    keys = {k: i for i, k in enumerate(requests)}
    if not requests:
        return PointCache(keys, np.zeros((setup.num_frames, 0, 3)), None)
    joints = np.array([k[0] for k in requests])
    offsets = np.array([k[1] for k in requests])
    y = features(setup, v)
    if isinstance(setup.layout, PointLayout):         # a point model: "joint" = point index
        points, jac_q = point_layout_jacobian(setup.layout, y, joints)
    else:
        points, jac_q = pose_point_jacobian(setup.layout, v[:, FRAME_POS], v[:, FRAME_HEADING],
                                            y, joints, offsets)
    return PointCache(keys, points, _state_jacobian(setup, jac_q) if jacobians else None)


def position_residuals(setup, cache: PointCache, c, scale: np.ndarray | None = None
                       ) -> ResidualGroups:
    """``sqrt(w) (p_t - target_t)`` over the frames with a target; ``scale`` (G,) are
    robust-loss weights (IRLS)."""
    seen = ~np.any(np.isnan(c.targets_world_m), axis=1)
    frames = c.frames[seen]
    k = cache.index(c.joint, c.offset_m)
    w = np.sqrt(c.weight) * (np.ones(len(frames)) if scale is None else np.sqrt(scale[seen]))
    res = w[:, None] * (cache.points[frames, k] - c.targets_world_m[seen])
    jac = None if cache.jacobians is None else w[:, None, None] * cache.jacobians[frames, k]
    return _single_frame(frames, res, jac if jac is not None else np.zeros(res.shape + (0,)))


def distance_residuals(setup, cache: PointCache, c) -> ResidualGroups:
    ka, kb = cache.index(c.joint_a, c.offset_a_m), cache.index(c.joint_b, c.offset_b_m)
    diff = cache.points[c.frames, ka] - cache.points[c.frames, kb]
    length = np.linalg.norm(diff, axis=1)
    w = np.sqrt(c.weight)
    res = w * (length - c.distances_m)[:, None]
    if cache.jacobians is None:
        return _single_frame(c.frames, res, np.zeros(res.shape + (0,)))
    direction = diff / np.maximum(length, 1e-12)[:, None]
    jac = w * np.einsum("ga,gan->gn", direction,
                        cache.jacobians[c.frames, ka] - cache.jacobians[c.frames, kb])
    return _single_frame(c.frames, res, jac[:, None, :])


def projection_residuals(setup, cache: PointCache, c) -> ResidualGroups:
    k = cache.index(c.joint, c.offset_m)
    cam = c.camera
    p_cam = cache.points[c.frames, k] @ cam.world2cam_rot.T + cam.world2cam_t_m
    h = p_cam @ cam.intrinsics.T                                         # homogeneous pixels
    depth = h[:, 2:3]
    pixel = h[:, :2] / depth
    w = np.sqrt(c.weight)
    res = w * (pixel - c.pixels)
    if cache.jacobians is None:
        return _single_frame(c.frames, res, np.zeros(res.shape + (0,)))
    dh = np.einsum("ab,bc,gcn->gan", cam.intrinsics, cam.world2cam_rot,
                   cache.jacobians[c.frames, k])
    jac = w * (dh[:, :2] - pixel[:, :, None] * dh[:, 2:3]) / depth[:, :, None]
    return _single_frame(c.frames, res, jac)


def contact_residuals(setup, cache: PointCache, c) -> list[ResidualGroups]:
    """The point does not move from frame to frame over start..end; optionally its height
    is the ground's."""
    k = cache.index(c.joint, c.offset_m)
    w = np.sqrt(c.weight)
    frames = np.arange(c.start + 1, c.end + 1)
    out = []
    if len(frames):
        res = w * (cache.points[frames, k] - cache.points[frames - 1, k])
        jac = np.zeros(res.shape + (2, setup.frame_size))
        if cache.jacobians is not None:
            jac[:, :, 0] = -w * cache.jacobians[frames - 1, k]
            jac[:, :, 1] = w * cache.jacobians[frames, k]
        out.append(ResidualGroups(np.stack([frames - 1, frames], axis=1), res, jac))
    if c.ground_height_m is not None:
        frames = np.arange(c.start, c.end + 1)
        res = w * (cache.points[frames, k, 1:2] - c.ground_height_m)
        jac = (np.zeros(res.shape + (setup.frame_size,)) if cache.jacobians is None
               else w * cache.jacobians[frames, k, 1:2])
        out.append(_single_frame(frames, res, jac))
    return out


def orientation_residuals(setup, v: np.ndarray, joint: int, frames: np.ndarray,
                          rot_target_world: np.ndarray, weight: float, jacobians: bool
                          ) -> ResidualGroups:
    """``sqrt(w) log(R_target^T R_joint)`` (world rotations)."""
    y = features(setup, v[frames], frames)
    rot, jac_q = pose_orientation_jacobian(setup.layout, v[frames, FRAME_POS],
                                           v[frames, FRAME_HEADING], y, np.array([joint]))
    rot, jac_q = rot[:, 0], jac_q[:, 0]
    err = rotvec_from_matrix(np.swapaxes(rot_target_world, -1, -2) @ rot)
    w = np.sqrt(weight)
    res = w * err
    if not jacobians:
        return _single_frame(frames, res, np.zeros(res.shape + (0,)))
    # rot(q + dq) = exp(skew(omega)) rot = rot exp(skew(rot^T omega))
    body = np.swapaxes(rot, -1, -2) @ _state_jacobian(setup, jac_q)
    jac = w * inverse_right_jacobian(err) @ body
    return _single_frame(frames, res, jac)


def robust_weights(residual_norm: np.ndarray, scale: float) -> np.ndarray:
    """Cauchy IRLS weights ``1 / (1 + (r / scale)^2)``: a swapped or ghost marker far from
    its prediction loses its pull."""
    return 1.0 / (1.0 + (residual_norm / scale) ** 2)


def joint_feature_dims(layout: PoseLayout, joint: int) -> np.ndarray:
    """The three feature dimensions of a modelled joint's rotation vector."""
    where = np.flatnonzero(layout.modelled_joints == joint)
    if not len(where):
        name = layout.skeleton.names[joint]
        raise ValueError(f"joint {name!r} is not in the model (it never moves in the "
                         "training data, or it is the body root)")
    start = NUM_TILT + 3 * int(where[0])
    return np.arange(start, start + 3)
