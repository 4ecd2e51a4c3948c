"""Offline MAP motion synthesis (paper §5.3): set up the problem from the constraints, start
from the linear interpolation of the key frames, and minimise the objective of
`solver.objective` with Levenberg-Marquardt on the block-banded normal equations."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from solver.banded import NormalEquations, ResidualGroups
from solver.constraints import ConstraintSet, KeyFrames
from solver.model import StatisticalModel
from solver.objective import (FRAME_HEADING, FRAME_POS, Majoriser, PriorWeights,
                              SynthesisSetup, contact_residuals, distance_residuals,
                              dynamics_residuals, feature_residuals, features, frame_states,
                              initial_state_residuals, joint_feature_dims, majoriser_at,
                              orientation_residuals, point_cache, point_requests,
                              position_residuals, projection_residuals, robust_weights,
                              root_pose_residuals, root_residuals, state_residuals)
from solver.pose import (NUM_GLOBAL, PoseFeatures, PoseLayout, features_from_motion,
                         motion_from_features)
from solver.posterior import (banded_factor, banded_frame_covariances, banded_style_bias,
                              joint_position_sigma_m, with_style)
from solver.rotations import relative_rotvec, slerp
from solver.skeleton import Motion, Skeleton
from solver.spline import SplineBasis, spline_basis

#: Scale of the robust (Cauchy) loss on measured markers, metres.
ROBUST_SCALE_M = 0.05


@dataclass(frozen=True)
class SolverSettings:
    max_iterations: int = 30
    #: Stop when an accepted step lowers the objective by less than this fraction.
    tolerance: float = 1e-5
    initial_damping: float = 1e-4
    prior: PriorWeights = field(default_factory=PriorWeights)
    #: Frames between the knots of a cubic B-spline over the unknowns, or None for one set
    #: of unknowns per frame.
    spline_spacing: int | None = None


@dataclass(frozen=True, eq=False)
class SolveResult:
    """The synthesised motion, its frame variables (T, n), and the objective per iteration
    (index 0: the initial guess); with ``uncertainty``, each frame's joints' posterior scale
    (T, J), m (`joint_sigma_m`)."""

    motion: Motion
    variables: np.ndarray
    objective: list[float]
    iterations: int
    seconds: float
    converged: bool
    joint_sigma_m: np.ndarray | None = None


def output_layout(model: StatisticalModel, skeleton: Skeleton) -> PoseLayout:
    """The model's pose layout on the user's skeleton (same joint tree, own bone lengths)."""
    model_skel = model.layout.skeleton
    if skeleton.names != model_skel.names or not np.array_equal(skeleton.parents,
                                                                 model_skel.parents):
        raise ValueError("the skeleton's joints differ from the model's: expected "
                         f"{', '.join(model_skel.names)}")
    return replace(model.layout, skeleton=skeleton)


def interpolate_keys(layout: PoseLayout, keys: KeyFrames, num_frames: int, fps: float
                     ) -> Motion:
    """Linear interpolation of key frames (the paper's first baseline): each joint's local
    rotation by slerp, the root position linearly; held constant before the first key and
    after the last."""
    order = np.argsort(keys.frames)
    frames = keys.frames[order]
    rot, root = keys.rot_local[order], keys.root_pos_world_m[order]
    t = np.arange(num_frames)
    upper = np.clip(np.searchsorted(frames, t, side="right"), 1, max(len(frames) - 1, 1))
    lower = upper - 1
    if len(frames) == 1:
        lower = upper = np.zeros(num_frames, dtype=int)
        weight = np.zeros(num_frames)
    else:
        span = frames[upper] - frames[lower]
        weight = np.clip((t - frames[lower]) / span, 0.0, 1.0)
    rot_t = slerp(rot[lower], rot[upper], np.broadcast_to(weight[:, None], rot[lower].shape[:2]))
    root_t = root[lower] + weight[:, None] * (root[upper] - root[lower])
    offsets_m = layout.skeleton.offsets_m
    pos = np.broadcast_to(offsets_m, (num_frames,) + offsets_m.shape).copy()
    pos[:, 0] = root_t
    return Motion(layout.skeleton, rot_t, pos, fps)


def interpolate_rows(frames: np.ndarray, rows: np.ndarray, num_frames: int) -> np.ndarray:
    """Per-column linear interpolation of rows (K, d) given at frames (K,), held constant
    outside."""
    order = np.argsort(frames)
    return np.stack([np.interp(np.arange(num_frames), frames[order], rows[order, d])
                     for d in range(rows.shape[1])], axis=1)


@dataclass(frozen=True, eq=False)
class KeyFrameStart:
    """The start a problem with key frames gets, for bodies and point models alike: the
    interpolated keys' states (T, dx) as the initial guess, the feature offsets (T, dy) that
    meet the keys' out-of-subspace parts (interpolated between them), the keys' states
    (K, dx), the dynamics' anchor (their mean) and the history before the first frame (the
    first key's state, repeated for the model's order)."""

    states: np.ndarray
    offsets: np.ndarray
    key_states: np.ndarray
    anchor: np.ndarray
    history: np.ndarray


def key_frame_start(model: StatisticalModel, key_frames: np.ndarray, init_y: np.ndarray
                    ) -> KeyFrameStart:
    """`KeyFrameStart` from the features ``init_y`` (T, dy) of an initial motion that passes
    through the key frames at ``key_frames`` (K,)."""
    pca = model.pca
    key_y = init_y[key_frames]
    key_states = pca.states_from_features(key_y)
    offsets = interpolate_rows(key_frames, key_y - pca.features_from_states(key_states),
                               len(init_y))
    first = key_states[np.argmin(key_frames)]
    return KeyFrameStart(pca.states_from_features(init_y - offsets), offsets, key_states,
                         key_states.mean(axis=0),
                         np.repeat(first[None], model.dynamics.order, axis=0))


def heading_from_points(layout: PoseLayout, model: StatisticalModel,
                        constraints: ConstraintSet, root_pos: np.ndarray) -> np.ndarray:
    """An initial heading per frame for problems without key frames: the yaw that best turns
    the mean pose's points onto their position targets about the root, in the ground plane
    (2D Procrustes), unwrapped and interpolated over frames without enough targets; 0 where
    no frame has any."""
    targets = [c for c in constraints.positions if c.joint != layout.body_root]
    t_count = constraints.num_frames
    if not targets:
        return np.zeros(t_count)
    from solver.pose import pose_forward
    from solver.kinematics import points_world
    rest_y = model.pca.mean[None]
    rot_w, pos_w = pose_forward(layout, np.zeros((1, 3)), np.zeros(1), rest_y)
    cross = np.zeros(t_count)
    dot = np.zeros(t_count)
    ground = [i for i in range(3) if i != 1]
    for c in targets:
        rest = points_world(rot_w, pos_w, np.array([c.joint]), c.offset_m[None])[0, 0]
        a = rest[ground]                                         # (x, z) of the mean pose
        b = c.targets_world_m[:, ground] - root_pos[c.frames][:, ground]
        ok = ~np.any(np.isnan(b), axis=1)
        # yaw psi turns (x, z) by R_y: x' = cos x + sin z, z' = -sin x + cos z
        dot[c.frames[ok]] += a[0] * b[ok, 0] + a[1] * b[ok, 1]
        cross[c.frames[ok]] += a[1] * b[ok, 0] - a[0] * b[ok, 1]
    known = np.hypot(cross, dot) > 1e-9
    if not known.any():
        return np.zeros(t_count)
    heading = np.unwrap(np.arctan2(cross[known], dot[known]))
    return np.interp(np.arange(t_count), np.flatnonzero(known), heading)


def build_setup(model: StatisticalModel, skeleton: Skeleton, constraints: ConstraintSet,
                prior: PriorWeights) -> tuple[SynthesisSetup, np.ndarray]:
    """The fixed parts of the problem and the initial guess v0 (T, n)."""
    layout = output_layout(model, skeleton)
    pca = model.pca
    t_count, dx, dy = constraints.num_frames, model.num_states, layout.num_features
    keys = constraints.keyframes
    v0 = np.zeros((t_count, NUM_GLOBAL + dx))
    offsets = np.zeros((t_count, dy))
    history = None
    key_targets = None
    if keys is not None and len(keys.frames):
        # The interpolation passes through every key, and its features are continuous over
        # the whole motion: take the keys' targets from it so they share its branches
        # (heading unwrapped, rotation vectors past pi).
        init = features_from_motion(layout, interpolate_keys(layout, keys, t_count,
                                                             constraints.fps))
        start = key_frame_start(model, keys.frames, init.y)
        key_targets = (init.root_pos_world_m[keys.frames], init.heading_rad[keys.frames],
                       start.key_states)
        offsets, anchor, history = start.offsets, start.anchor, start.history
        v0[:, FRAME_POS] = init.root_pos_world_m
        v0[:, FRAME_HEADING] = init.heading_rad
        v0[:, frame_states(dx)] = start.states
    else:
        anchor = np.zeros(dx)
        root_tracks = [c for c in constraints.positions
                       if c.joint == layout.body_root and not np.any(c.offset_m)]
        for c in root_tracks:
            seen = ~np.any(np.isnan(c.targets_world_m), axis=1)
            if seen.sum():
                v0[:, FRAME_POS] = interpolate_rows(c.frames[seen], c.targets_world_m[seen],
                                                    t_count)
        v0[:, FRAME_HEADING] = heading_from_points(layout, model, constraints,
                                                   v0[:, FRAME_POS])
    retarget_states = None
    if constraints.retarget is not None:
        rot = constraints.retarget.rot_local
        source = Motion(layout.skeleton, rot, np.broadcast_to(
            layout.skeleton.offsets_m, rot.shape[:2] + (3,)), constraints.fps)
        retarget_states = pca.states_from_features(features_from_motion(layout, source).y
                                                   - offsets)
    root = v0[:, :NUM_GLOBAL]
    velocity = root[1:] - root[:-1]
    setup = SynthesisSetup(model, layout, constraints, anchor, history, offsets, velocity,
                           prior, key_targets, retarget_states)
    return setup, v0


def residual_groups(setup: SynthesisSetup, v: np.ndarray, major: Majoriser,
                    jacobians: bool = True, robust: dict | None = None
                    ) -> list[tuple[str, ResidualGroups]]:
    """Every term of the objective at v, named."""
    cs = setup.constraints
    layout = setup.layout
    out: list[tuple[str, ResidualGroups]] = [
        ("dynamics", dynamics_residuals(setup, v, major, jacobians))]
    if setup.history_states is None:
        out.append(("initial_state", initial_state_residuals(setup, v, major)))
    out += [("root", g) for g in root_residuals(setup, v)]
    if setup.key_targets is not None:
        k = cs.keyframes
        root_pos, heading, states = setup.key_targets
        out.append(("keyframes", root_pose_residuals(setup, v, k.frames, root_pos, heading,
                                                     k.weight)))
        out.append(("keyframes", state_residuals(setup, v, k.frames, states, k.weight)))
    for kind, group in (("pose", cs.poses), ("joint_angle", cs.joint_angles)):
        for c in group:
            dims = np.concatenate([joint_feature_dims(layout, j) for j in c.joints])
            targets = relative_rotvec(layout.reference_rot[c.joints][None], c.rot_local)
            out.append((kind, feature_residuals(setup, v, c.frames, dims,
                                                targets.reshape(len(c.frames), -1), c.weight)))
    for c in cs.orientations:
        out.append(("orientation", orientation_residuals(setup, v, c.joint, c.frames,
                                                         c.rot_world, c.weight, jacobians)))
    requests = point_requests(cs)
    if requests:
        cache = point_cache(setup, v, requests, jacobians)
        for i, c in enumerate(cs.positions):
            scale = None if robust is None else robust.get(i)
            out.append(("position", position_residuals(setup, cache, c, scale)))
        for c in cs.distances:
            out.append(("distance", distance_residuals(setup, cache, c)))
        for c in cs.projections:
            out.append(("projection", projection_residuals(setup, cache, c)))
        for c in cs.contacts:
            out += [("contact", g) for g in contact_residuals(setup, cache, c)]
    if setup.retarget_states is not None:
        out.append(("retarget", state_residuals(setup, v, np.arange(cs.num_frames),
                                                setup.retarget_states, cs.retarget.weight)))
    return out


def _robust_scales(setup: SynthesisSetup, v: np.ndarray) -> dict | None:
    """IRLS weights of robust position constraints at v."""
    robust = {i: c for i, c in enumerate(setup.constraints.positions) if c.robust}
    if not robust:
        return None
    cache = point_cache(setup, v, point_requests(setup.constraints), jacobians=False)
    scales = {}
    for i, c in robust.items():
        k = cache.index(c.joint, c.offset_m)
        err = np.linalg.norm(cache.points[c.frames, k] - c.targets_world_m, axis=1)
        scales[i] = robust_weights(np.nan_to_num(err), ROBUST_SCALE_M)
    return scales


def total_cost(groups) -> float:
    return float(sum(g.cost for _, g in groups))


@dataclass(frozen=True, eq=False)
class Unknowns:
    """What the optimiser moves: the frames themselves, or cubic B-spline control points
    (`solver.spline`) that the frames blend."""

    count: int
    bandwidth: int
    spline: SplineBasis | None = None

    def frames(self, p: np.ndarray) -> np.ndarray:
        return p if self.spline is None else self.spline.frames(p)

    def groups(self, groups: list[tuple[str, ResidualGroups]]) -> list[ResidualGroups]:
        return [g if self.spline is None else self.spline.groups(g) for _, g in groups]


def unknowns_for(setup: SynthesisSetup, settings: SolverSettings) -> Unknowns:
    if settings.spline_spacing is None:
        return Unknowns(setup.num_frames, setup.bandwidth)
    basis = spline_basis(setup.num_frames, settings.spline_spacing)
    return Unknowns(basis.count, basis.bandwidth(setup.bandwidth), basis)


def minimise(setup: SynthesisSetup, v0: np.ndarray, settings: SolverSettings,
             on_iteration=None) -> tuple[np.ndarray, list[float], int, bool]:
    """Levenberg-Marquardt with Marquardt scaling; a step is taken only when the objective
    (majorised with the iteration's responsibilities and robust weights) falls. Returns the
    frame variables, the objective per iteration, the iterations and whether it converged."""
    unknowns = unknowns_for(setup, settings)
    p = v0.copy() if unknowns.spline is None else unknowns.spline.fit(v0)
    v = unknowns.frames(p)
    damping = settings.initial_damping
    major = majoriser_at(setup, v)
    robust = _robust_scales(setup, v)
    groups = residual_groups(setup, v, major, True, robust)
    cost = total_cost(groups)
    history = [cost]
    converged = False
    iterations = 0
    for iterations in range(1, settings.max_iterations + 1):
        eq = NormalEquations(unknowns.count, setup.frame_size, unknowns.bandwidth)
        for g in unknowns.groups(groups):
            eq.add(g)
        accepted = False
        for _ in range(12):
            trial = p + eq.solve(damping)
            trial_v = unknowns.frames(trial)
            trial_cost = total_cost(residual_groups(setup, trial_v, major, False, robust))
            if trial_cost < cost:
                accepted = True
                break
            damping *= 10.0
        if not accepted:
            converged = True
            break
        damping = max(damping / 3.0, 1e-9)
        p, v = trial, trial_v
        major = majoriser_at(setup, v)
        robust = _robust_scales(setup, v)
        groups = residual_groups(setup, v, major, True, robust)
        new_cost = total_cost(groups)
        history.append(new_cost)
        if on_iteration is not None:
            on_iteration(iterations, new_cost)
        decrease = (cost - trial_cost) / max(cost, 1e-300)
        cost = new_cost
        if decrease < settings.tolerance:
            converged = True
            break
    return v, history, iterations, converged


def motion_from_variables(setup: SynthesisSetup, v: np.ndarray) -> Motion:
    feats = PoseFeatures(v[:, FRAME_POS].copy(), v[:, FRAME_HEADING].copy(),
                         features(setup, v))
    return motion_from_features(setup.layout, feats, setup.constraints.fps)


#: The objective's prior terms (`residual_groups`' names); the rest are the constraints.
PRIOR_TERMS = ("dynamics", "initial_state", "root")


def joint_sigma_m(setup: SynthesisSetup, v: np.ndarray) -> np.ndarray:
    """(T, J) each frame's joints' posterior world-position scale (m) at the solution v
    (`solver.posterior`: the block-banded Gauss-Newton Hessian of the objective, frame
    unknowns, the mixtures' responsibilities and robust weights taken at v; and the bias a
    take's style leaves where only the prior sees the pose)."""
    groups = residual_groups(setup, v, majoriser_at(setup, v), True, _robust_scales(setup, v))
    eq = NormalEquations(setup.num_frames, setup.frame_size, setup.bandwidth)
    data = NormalEquations(setup.num_frames, setup.frame_size, setup.bandwidth)
    for name, g in groups:
        eq.add(g)
        if name not in PRIOR_TERMS:
            data.add(g)
    factor = banded_factor(eq)
    covariances = banded_frame_covariances(eq, factor)
    style = setup.model.calibration.style_covariance
    if style is not None:
        covariances = with_style(covariances, banded_style_bias(eq, data, len(style), factor),
                                 style)
    return joint_position_sigma_m(setup.layout, setup.model.pca, v, covariances,
                                  features(setup, v))


def synthesise(model: StatisticalModel, skeleton: Skeleton, constraints: ConstraintSet,
               settings: SolverSettings = SolverSettings(), on_iteration=None,
               uncertainty: bool = False) -> SolveResult:
    """The MAP motion for the constraints on the given skeleton (and with ``uncertainty``
    its joints' posterior scales, not in ``seconds``)."""
    start = time.perf_counter()
    setup, v0 = build_setup(model, skeleton, constraints, settings.prior)
    v, history, iterations, converged = minimise(setup, v0, settings, on_iteration)
    motion = motion_from_variables(setup, v)
    seconds = time.perf_counter() - start
    sigma = joint_sigma_m(setup, v) if uncertainty else None
    return SolveResult(motion, v, history, iterations, seconds, converged, sigma)
