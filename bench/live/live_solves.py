"""The methods of `bench.live.bench_live` on the same markers: live (the receding horizon),
offline (the MAP solve of the whole clip), ik and pca-ik (per-frame, no prior), and issue 17's
yardstick (per-frame PCA-IK, warm-started and damped; `bench.yardstick`).

The benchmark is described in the docstring of `bench.live.bench_live`; "module docstring"
below means that one.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from bench.yardstick import YardstickPca, solve_yardstick
from runtime.types.marker_set import MarkerSet
from solver.baselines import smoothness_model
from solver.constraints import DEFAULT_WEIGHTS, ConstraintSet, PointPosition
from solver.horizon import AlignedOutput, HorizonSettings, RecedingHorizon
from solver.objective import FRAME_HEADING, FRAME_POS, PriorWeights
from solver.pose import PoseFeatures, motion_from_features
from solver.synthesis import (SolverSettings, build_setup, heading_from_points, minimise,
                              motion_from_variables, output_layout)

FPS = 30.0
METHODS = ("live", "offline", "ik", "pca-ik", "yardstick")

#: Offline: the live objective over the whole clip (module docstring).
OFFLINE_SETTINGS = SolverSettings(prior=HorizonSettings().prior)
#: Per-frame baselines: no term couples frames.
NO_PRIOR = PriorWeights(dynamics=0.0, root_acceleration=0.0, root_velocity=0.0)


def marker_constraints(marker_set: MarkerSet, markers: np.ndarray,
                       weight: float = DEFAULT_WEIGHTS["position"]) -> ConstraintSet:
    t = len(markers)
    return ConstraintSet(t, FPS, positions=tuple(
        PointPosition(int(j), off, np.arange(t), markers[:, i], weight, robust=True)
        for i, (j, off) in enumerate(zip(marker_set.joints, marker_set.offsets_m))))


def solve_live(model, skeleton, marker_set, markers, fps: float = FPS,
               settings: HorizonSettings = HorizonSettings()) -> tuple:
    """The motion given out, frame for frame with ``markers`` whatever the lag
    (`AlignedOutput`), each step's time (ns), one fresh solver, and each output frame's joints'
    posterior scales (T, J) as `pantomap live --uncertainty` writes them (`FramePoses`; not
    in the step times)."""
    horizon = RecedingHorizon.for_marker_set(model, skeleton, marker_set, fps,
                                             replace(settings, uncertainty=True))
    return run_horizon(horizon, model, skeleton, markers, fps)


def run_horizon(horizon: RecedingHorizon, model, skeleton, markers, fps: float = FPS) -> tuple:
    """`solve_live` with a live solver already made (a variant of `RecedingHorizon`)."""
    aligned = AlignedOutput(horizon)
    poses, sigma, step_ns = [], [], []
    for i, frame in enumerate(markers):
        start = time.perf_counter_ns()
        pose = horizon.step(frame)
        step_ns.append(time.perf_counter_ns() - start)
        covered = aligned.covered(i, pose)
        poses += [p for _, p in covered]
        if covered:
            sigma += [horizon.joint_sigma_m(horizon.emitted_lag)] * len(covered)
    trailing = aligned.finish()
    poses += [p for _, p in trailing]
    sigma += [horizon.joint_sigma_m(len(trailing) - 1 - k) for k in range(len(trailing))]
    feats = PoseFeatures(np.concatenate([p.root_pos_world_m for p in poses]),
                         np.concatenate([p.heading_rad for p in poses]),
                         np.concatenate([p.y for p in poses]))
    return (motion_from_features(output_layout(model, skeleton), feats, fps), step_ns,
            np.array(sigma))


def solve_offline(model, skeleton, marker_set, markers):
    """`synthesise`'s own steps, except that without a root marker the start's root and
    heading come from the markers (`per_frame_roots`; module docstring)."""
    cs = marker_constraints(marker_set, markers)
    setup, v0 = build_setup(model, skeleton, cs, OFFLINE_SETTINGS.prior)
    if not np.any(on_root_centre(setup.layout, marker_set)):
        v0[:, FRAME_POS] = per_frame_roots(setup.layout, marker_set, markers)
        v0[:, FRAME_HEADING] = heading_from_points(setup.layout, model, cs, v0[:, FRAME_POS])
    v, _, _, _ = minimise(setup, v0, OFFLINE_SETTINGS)
    return motion_from_variables(setup, v)


def on_root_centre(layout, marker_set: MarkerSet) -> np.ndarray:
    """(M,) bool: markers on the body root's centre (a root track)."""
    return (marker_set.joints == layout.body_root) & ~np.any(marker_set.offsets_m, axis=1)


def per_frame_roots(layout, marker_set: MarkerSet, markers: np.ndarray) -> np.ndarray:
    """Each frame's start root position: its root marker if seen, else its seen markers'
    centre; frames with no marker interpolated."""
    seen = ~np.isnan(markers[..., 0])                                   # (T, M)
    on_root = on_root_centre(layout, marker_set)
    root = np.full((len(markers), 3), np.nan)
    for t in range(len(markers)):
        pick = seen[t] & on_root if np.any(seen[t] & on_root) else seen[t]
        if pick.any():
            root[t] = markers[t, pick].mean(axis=0)
    known = np.flatnonzero(~np.isnan(root[:, 0]))
    if not len(known):
        return np.zeros_like(root)
    return np.stack([np.interp(np.arange(len(root)), known, root[known, a]) for a in range(3)],
                    axis=1)


def solve_per_frame(model, skeleton, marker_set, markers, space: str):
    baseline = smoothness_model(model, space)
    cs = marker_constraints(marker_set, markers)
    setup, v0 = build_setup(baseline, skeleton, cs, NO_PRIOR)
    # build_setup starts every frame at the mean pose (states 0); place and turn it.
    v0[:, FRAME_POS] = per_frame_roots(setup.layout, marker_set, markers)
    v0[:, FRAME_HEADING] = heading_from_points(setup.layout, baseline, cs, v0[:, FRAME_POS])
    v, _, _, _ = minimise(setup, v0, SolverSettings())
    return motion_from_variables(setup, v)


def solve(method: str, model, skeleton, marker_set, markers,
          live: HorizonSettings = HorizonSettings(),
          yardstick: YardstickPca | None = None) -> tuple:
    """The motion, per-frame step times and joint posterior scales (T, J) (live only, else
    None); ``live`` is the live solver's settings, ``yardstick`` the fold's yardstick PCA
    (needed by that method only)."""
    if method == "yardstick":
        if yardstick is None:
            raise ValueError("the yardstick method needs the fold's YardstickPca")
        return solve_yardstick(yardstick, skeleton, marker_set.joints, marker_set.offsets_m,
                               markers, FPS), None, None
    if method == "live":
        return solve_live(model, skeleton, marker_set, markers, settings=live)
    if method == "offline":
        return solve_offline(model, skeleton, marker_set, markers), None, None
    return solve_per_frame(model, skeleton, marker_set, markers,
                           {"ik": "pose", "pca-ik": "pca"}[method]), None, None
