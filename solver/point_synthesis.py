"""Offline MAP synthesis for a point model (paper §6.2, facial animation), and its baselines.

The same objective and optimiser as a body (`solver.objective`, `solver.synthesis.minimise`):
dynamics, control and initial-state priors, key frames, point positions, distances and
projections, on the configuration of `solver.point_layout`. What differs is only the set-up:
the key frames are point positions, interpolated linearly for the initial guess (paper §5.3),
and there is no root to place (the per-frame global variables stay at zero).

Baselines, as for bodies (paper §6.3):

interp
    `interpolate_point_keys`: each point linearly between the key frames, held before the
    first and after the last.
per-frame
    `solve_per_frame`: least squares in the PCA subspace frame by frame, no dynamics. Each
    frame's state minimises its own constraints plus a weak ridge towards the anchor state
    (`PER_FRAME_RIDGE_SCALE`: only so that directions no constraint sees stay put); frames
    without any constraint take the state linearly interpolated between the nearest frames
    that have one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from solver.constraints import ConstraintSet, PointKeyFrames
from solver.gmm import GaussianMixture
from solver.model import LinearDynamics, StatisticalModel
from solver.objective import PriorWeights, SynthesisSetup, features, frame_states
from solver.point_layout import PointLayout, points_from_features
from solver.pose import NUM_GLOBAL
from solver.synthesis import SolverSettings, interpolate_rows, key_frame_start, minimise

#: The per-frame baseline's ridge variance, as a multiple of the model's total retained PCA
#: variance: large, so that it is least squares wherever the constraints see.
PER_FRAME_RIDGE_SCALE = 100.0


@dataclass(frozen=True, eq=False)
class PointSolveResult:
    """The synthesised points (T, P, 3) in the head frame (metres), the frame variables
    (T, n), the objective per iteration (index 0: the initial guess)."""

    points_head_m: np.ndarray
    variables: np.ndarray
    objective: list[float]
    iterations: int
    seconds: float
    converged: bool


def interpolate_point_keys(keys: PointKeyFrames, num_frames: int) -> np.ndarray:
    """Linear interpolation of the key frames' points -> (T, P, 3)."""
    k, p, _ = keys.points_head_m.shape
    rows = interpolate_rows(keys.frames, keys.points_head_m.reshape(k, 3 * p), num_frames)
    return rows.reshape(num_frames, p, 3)


def _check_point_constraints(layout: PointLayout, cs: ConstraintSet) -> None:
    if cs.poses or cs.orientations or cs.joint_angles or cs.retarget is not None:
        raise ValueError("a point model takes key frames, positions, distances, projections "
                         "and contacts only (no poses, orientations, joint angles or "
                         "retargeting)")
    if cs.keyframes is not None and not isinstance(cs.keyframes, PointKeyFrames):
        raise ValueError("a point model needs point key frames, not skeleton poses")
    if cs.keyframes is not None and cs.keyframes.points_head_m.shape[1] != layout.num_points:
        raise ValueError(f"the key frames hold {cs.keyframes.points_head_m.shape[1]} points, "
                         f"the model {layout.num_points}")


def build_point_setup(model: StatisticalModel, constraints: ConstraintSet,
                      prior: PriorWeights, start_states: np.ndarray | None = None
                      ) -> tuple[SynthesisSetup, np.ndarray]:
    """The fixed parts of the problem and the initial guess v0 (T, n), as
    `solver.synthesis.build_setup` does for a body: key frames met closely through the
    feature offsets (their out-of-subspace parts, interpolated), the dynamics anchored at the
    mean of the keys' states, history padded with the first key.

    Without key frames, ``start_states`` (T, dx) -- the per-frame least-squares solution
    (`synthesise_points` computes it) -- is the initial guess and its mean the anchor: the
    clip's own mean face estimated from its constraints, where the training mean would pull
    every held-out face towards the training performances (as issue 17 found for bodies:
    BENCHMARKS.md)."""
    layout = model.layout
    if not isinstance(layout, PointLayout):
        raise ValueError("not a point model")
    _check_point_constraints(layout, constraints)
    t_count, dx, dy = constraints.num_frames, model.num_states, layout.num_features
    keys = constraints.keyframes
    v0 = np.zeros((t_count, NUM_GLOBAL + dx))
    offsets = np.zeros((t_count, dy))
    history = key_targets = None
    anchor = np.zeros(dx)
    if keys is not None and len(keys.frames):
        start = key_frame_start(model, keys.frames,
                                interpolate_point_keys(keys, t_count).reshape(t_count, dy))
        v0[:, frame_states(dx)] = start.states
        key_targets = (np.zeros((len(keys.frames), 3)), np.zeros(len(keys.frames)),
                       start.key_states)
        offsets, anchor, history = start.offsets, start.anchor, start.history
    elif start_states is not None:
        v0[:, frame_states(dx)] = start_states
        anchor = start_states.mean(axis=0)
    setup = SynthesisSetup(model, layout, constraints, anchor, history, offsets,
                           np.zeros((max(t_count - 1, 0), NUM_GLOBAL)), prior, key_targets)
    return setup, v0


def synthesise_points(model: StatisticalModel, constraints: ConstraintSet,
                      settings: SolverSettings = SolverSettings(), on_iteration=None
                      ) -> PointSolveResult:
    """The MAP point motion for the constraints (head frame)."""
    start = time.perf_counter()
    start_states = None
    if constraints.keyframes is None and model.dynamics.transition.any():
        per_frame = solve_per_frame(model, constraints, settings)
        start_states = model.pca.states_from_features(
            per_frame.points_head_m.reshape(constraints.num_frames, -1))
    setup, v0 = build_point_setup(model, constraints, settings.prior, start_states)
    v, history, iterations, converged = minimise(setup, v0, settings, on_iteration)
    points = points_from_features(features(setup, v))
    return PointSolveResult(points, v, history, iterations, time.perf_counter() - start,
                            converged)


def per_frame_model(model: StatisticalModel) -> StatisticalModel:
    """The no-dynamics baseline as a model: order 1, ``A = 0``, no controls, so the
    "dynamics" term is a weak ridge ``|x_t - mu|^2 / sigma^2`` that couples no frames."""
    dx = model.num_states
    variance = PER_FRAME_RIDGE_SCALE * float(np.sum(model.pca.variances[:dx]))
    dynamics = LinearDynamics(np.zeros((1, dx, dx)), np.zeros((dx, 0)), np.zeros(dx),
                              variance)
    no_controls = GaussianMixture(np.ones(1), np.zeros((1, 0)), np.zeros((1, 0, 0)))
    flat = GaussianMixture(np.ones(1), np.zeros((1, dx)), variance * np.eye(dx)[None])
    return replace(model, dynamics=dynamics, control_prior=no_controls,
                   initial_state_prior=flat, calibration=None, training={**model.training,
                                                       "baseline": "per-frame"})


def constrained_frames(cs: ConstraintSet) -> np.ndarray:
    """(T,) bool: frames that some constraint acts on."""
    seen = np.zeros(cs.num_frames, dtype=bool)
    if cs.keyframes is not None:
        seen[cs.keyframes.frames] = True
    for c in cs.positions:
        seen[c.frames[~np.any(np.isnan(c.targets_world_m), axis=1)]] = True
    for c in cs.distances + cs.projections:
        seen[c.frames] = True
    for c in cs.contacts:
        seen[c.start:c.end + 1] = True
    return seen


def solve_per_frame(model: StatisticalModel, constraints: ConstraintSet,
                    settings: SolverSettings = SolverSettings()) -> PointSolveResult:
    """The per-frame least-squares baseline (module docstring)."""
    result = synthesise_points(per_frame_model(model), constraints, settings)
    seen = constrained_frames(constraints)
    points = result.points_head_m
    if seen.any() and not seen.all():
        t_count = constraints.num_frames
        flat = points.reshape(t_count, -1)
        filled = interpolate_rows(np.flatnonzero(seen), flat[seen], t_count)
        points = filled.reshape(points.shape)
    return replace(result, points_head_m=points)
