"""How well the live solver predicts the markers of the next frame when every label it is given
is right (issue 19): the body the two-camera labeller follows, with the labelling taken out.

    PANTOMAP_FOLD_CACHE=/tmp/foldcache .venv/bin/python -m bench.cameras.bench_body_prediction
        [--shared ../shared/mocap] [--segments-per-subject 6]
        [--out bench/results/body_prediction.json]

Takes. `bench.cameras.bench_labelling`'s (`labelling_takes`: held-out walks side-on, both
marker sets, clean and jittered), but no images are labelled. Each frame the solver is given
the take's true markers as the rig measures them: each marker's two true pixels, moved by the
condition's spot jitter (1 px per image axis, afresh per view and frame, as the rig draws its
spots), triangulated (`capture.triangulation.triangulate`). So the points carry the rig's own
noise, 3 cm along the depth at 1 px, and every label is right.

Visibility:
``all``
    every marker, every frame.
``unmerged``
    only the markers whose spot touches no other's in either view (no other within
    `bench.cameras.bench_labelling.MERGE_PX`): what a labeller could label at best, since a
    merged blob's point is neither marker's.
``rays``
    the unmerged markers as points, and each merged one as its rays
    (`capture.ray_observation`, given to the solver as an observation, ``information_m2``):
    in a view where it merged, the ray through the merged spots' centre, `MERGED_SIGMA_PX`
    across; in a view where its spot stands alone, the ray through its own jittered spot,
    the jitter across (at least the solver's noise floor). What a labeller that names the
    merged blobs' markers could give the solver at best.

The solver is the live one (`solver.horizon.RecedingHorizon.for_marker_set`, default
settings), and the prediction the labeller's (`runtime.live.body_following.MarkerPredictor`,
the newest two solved frames' markers extrapolated), as ``pantomap triangulate`` follows it.

Metrics, over the frames after the rest pose: the prediction's 3D error against the truth,
median and 90th percentile (mm), over the markers given to the solver in that frame
(``seen``) and those not (``hidden``); and the points' own error (``points``). ``rest``: the
same as ``seen`` over the rest pose's frames after the first, where the performer stands
still (a solver that holds still markers badly shows here first). The yardstick
beside it is `bench_labelling --modes truth --truth-noise-m S`: the labels a body with white
noise of S per axis gets (3D median about 1.5 S, 90th percentile 2.5 S).
"""

from __future__ import annotations

import os
import time

import numpy as np
from threadpoolctl import threadpool_limits

from bench.cameras.bench_labelling import (MERGE_PX, REST_S, labelling_takes, nearest_other_px,
                                           projected_px)
from bench.common import bench_arguments, write_report
from capture.ray_observation import pixel_rays, rays_information
from capture.triangulation import StereoGeometry, triangulate
from runtime.live.body_following import MarkerPredictor
from solver.horizon import RecedingHorizon
from solver.marker_noise import SIGMA_FLOOR_M

VISIBILITY = ("all", "unmerged", "rays")
#: How far across its ray a merged marker lies from the merged spots' centre, one standard
#: deviation in pixels: the spots within `MERGE_PX` of it, so within a disc of that radius,
#: whose per-axis spread is half the radius.
MERGED_SIGMA_PX = MERGE_PX / 2.0


def _extra(parser):
    parser.add_argument("--segments-per-subject", type=int, default=6)


def measured_points(take, frame: int, rng: np.random.Generator) -> np.ndarray:
    """(M, 3) the take's true markers at ``frame`` as the rig measures them (module
    docstring): their pixels in both views, jittered as the rig draws its spots,
    triangulated."""
    geometry = StereoGeometry.from_cameras(*take.cameras)
    pixels = [cam.undistort(cam.project(take.markers_world_m[frame])) for cam in take.cameras]
    jitter = take.settings.spot_jitter_px
    pixels = [p + rng.normal(0.0, jitter, p.shape) if jitter > 0 else p for p in pixels]
    return triangulate(geometry.projection0, geometry.projection1, *pixels)


def merged_observations(take, frame: int, pixels: list[np.ndarray], merged: np.ndarray,
                        near_m: np.ndarray, rng: np.random.Generator
                        ) -> tuple[np.ndarray, np.ndarray]:
    """The markers merged in a view (``merged`` (2, M) bool; ``pixels`` each view's true
    undistorted pixels (M, 2)) as their rays (module docstring, ``rays``): their points
    (M, 3) and information (M, 3, 3), NaN for the others; ``near_m`` (M, 3) the body's
    prediction (or the truth's mean before there is one)."""
    m = merged.shape[1]
    points, information = np.full((m, 3), np.nan), np.full((m, 3, 3), np.nan)
    jitter = take.settings.spot_jitter_px
    for k in np.flatnonzero(merged.any(axis=0)):
        origins, directions, sigmas = [], [], []
        for cam, px, alone in zip(take.cameras, pixels, ~merged):
            if alone[k]:
                spot, sigma_px = px[k], jitter
            else:
                group = np.linalg.norm(px - px[k], axis=1) <= MERGE_PX
                spot, sigma_px = px[group].mean(axis=0), MERGED_SIGMA_PX
            if jitter > 0:
                spot = spot + rng.normal(0.0, jitter, 2)
            origin, d = pixel_rays(cam, spot[None])
            depth_m = np.linalg.norm(near_m[k] - origin)
            origins.append(origin)
            directions.append(d[0])
            sigmas.append(max(sigma_px * depth_m / cam.matrix[0, 0], SIGMA_FLOOR_M))
        information[k], points[k] = rays_information(np.array(origins), np.array(directions),
                                                     np.array(sigmas), near_m[k])
    return points, information


def run_take(t, visibility: str) -> dict[str, list[np.ndarray]]:
    """One take through the solver (module docstring): the errors (m) of the prediction for
    the seen and the hidden markers, and of the points, frame by frame."""
    take = t.take
    rng = np.random.default_rng(take.settings.seed + 3)
    horizon = RecedingHorizon.for_marker_set(t.model, t.skeleton, t.marker_set, take.fps)
    predictor = MarkerPredictor()
    out = {"seen": [], "hidden": [], "points": [], "rest": []}
    every = np.ones((2, len(t.marker_set.names)), dtype=bool)
    for i in range(take.num_frames):
        truth = take.markers_world_m[i]
        points = measured_points(take, i, rng)
        merged = (np.zeros((2, len(truth)), dtype=bool) if visibility == "all" else
                  nearest_other_px(projected_px(take, i), every) <= MERGE_PX)
        shown = ~merged.any(axis=0)
        predicted = predictor()
        resting = take.timestamps_ns[i] - take.timestamps_ns[0] < REST_S * 1e9
        if predicted is not None and resting:
            out["rest"].append(np.linalg.norm(predicted - truth, axis=1)[shown])
        if predicted is not None and not resting:
            error = np.linalg.norm(predicted - truth, axis=1)
            out["seen"].append(error[shown])
            out["hidden"].append(error[~shown])
            out["points"].append(np.linalg.norm(points - truth, axis=1)[shown])
        markers, information = np.where(shown[:, None], points, np.nan), None
        if visibility == "rays":
            near = (predicted if predicted is not None
                    else np.broadcast_to(truth.mean(axis=0), truth.shape))
            pixels = [cam.undistort(cam.project(truth)) for cam in take.cameras]
            ray_points, information = merged_observations(take, i, pixels, merged, near, rng)
            markers = np.where(shown[:, None], points, ray_points)
        horizon.step(markers, information)
        predictor.update(horizon.newest_markers_world_m())
    return out


def summarise(errors: dict[str, list[np.ndarray]]) -> dict:
    out = {}
    for which, parts in errors.items():
        e = np.concatenate(parts + [np.zeros(0)])
        out[f"{which}_count"] = int(len(e))
        out[f"{which}_median_mm"] = float(1e3 * np.median(e)) if len(e) else float("nan")
        out[f"{which}_p90_mm"] = float(1e3 * np.percentile(e, 90)) if len(e) else float("nan")
    return out


def main() -> None:
    args = bench_arguments(__doc__, "body_prediction", _extra)
    started = time.perf_counter()
    load_before = os.getloadavg()[0]
    rows = {}
    with threadpool_limits(limits=1):
        for t in labelling_takes(args.shared, args.segments_per_subject):
            for visibility in VISIBILITY:
                got = run_take(t, visibility)
                key = (t.set_name, t.condition, visibility)
                for which, parts in got.items():
                    rows.setdefault(key, {}).setdefault(which, []).extend(parts)
    results = [{"markers": k[0], "condition": k[1], "visibility": k[2], **summarise(r)}
               for k, r in rows.items()]
    print(f"{'markers':8} {'condition':9} {'visibility':10} {'seen mm':>12} {'hidden mm':>12} "
          f"{'points mm':>12} {'rest mm':>12}   (prediction error, median/p90)")
    for r in results:
        print(f"{r['markers']:8} {r['condition']:9} {r['visibility']:10} "
              + " ".join(f"{r[f'{w}_median_mm']:6.1f}/{r[f'{w}_p90_mm']:<5.0f}"
                         for w in ("seen", "hidden", "points", "rest")))
    load = (load_before, os.getloadavg()[0])
    print(f"({time.perf_counter() - started:.0f} s, load average {load[0]:.1f} -> "
          f"{load[1]:.1f})")
    write_report(args.out, {"load_average": load, "seconds": time.perf_counter() - started,
                            "results": results})


if __name__ == "__main__":
    main()
