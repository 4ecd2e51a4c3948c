"""Facial animation from sparse constraints (paper §6.2): leave-one-take-out on the AnimFace
takes, MAP against the baselines, and the Figure 2 curve for faces.

    .venv/bin/python -m bench.faces.bench_face [--shared ../shared/mocap]
        [--out bench/results/face.json]
        [--scenarios a_keys3_track1,...]

For each of the three takes in turn, a point model is trained on the other two
(`runtime.offline.point_training`: rigid head motion removed, order 2, one control dimension, as the
paper) and windows of the held-out take (4 s, stride 4 s, at 30 fps), aligned to the model's
neutral frame the same way, are reconstructed from

(a) three key frames (first, middle, last) plus the trajectory of one point (Mouth_Lend);
(b) six points' 2D positions under a frontal pinhole camera at three key instants;
(c) the trajectories of six points (mouth corners, lip middles, brow middles);
(d) mouth width and height and both eyes' openness over time (four distances);
(e) key frames every 15th frame (issue 17's case against interp).

``--scenarios`` runs some of them only (the radius is then chosen on those).

Error: mean distance per point per frame (mm) from the capture, over every frame of every
window. Baselines: interp (linear interpolation of the key frames, (a) only) and per-frame
(least squares in the PCA subspace, no dynamics; `solver.point_synthesis`); mean-face (the
training mean at every frame, no constraints: the scale of the errors). The Figure 2
curve is `solver.crossval.crossvalidate_points` (one-step reconstruction error, mm) over the
same folds, plotted to ``face_fig2.png`` beside the JSON.

Model selection: the learned dynamics are scaled to a spectral radius, and each radius's model
is trained at it (`runtime.offline.point_training.train_point_model(...,
max_spectral_radius=r)`), so its calibrated densities describe the dynamics it runs (before
session 10 the benchmark scaled one model after training, and the densities described other
dynamics than the solved ones).
Within each fold the radius is chosen
from `RADII` by an inner leave-one-take-out over the fold's two training takes only: a model
trained on one of them reconstructs `INNER_WINDOWS_PER_TAKE` windows (evenly spread) of the
other in every scenario, and the radius of the lowest mean MAP error over all of those wins.
The held-out take is then reconstructed with that radius (method ``map``) and, for
comparison, with `TUNED_RADIUS` (``map-0.9-tuned``: the product's earlier default, picked on
this benchmark's own test windows, so not a held-out result, and still the product default
`POINT_MAX_SPECTRAL_RADIUS`). The inner
selection sees fewer windows than the outer evaluation so that the run stays within about
15 minutes on one core.
"""

from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from bench.common import bench_arguments, print_summary, summarise, write_report
from runtime.offline.point_training import (POINT_MAX_SPECTRAL_RADIUS, load_point_clips,
                                    read_point_file, train_point_model)
from runtime.offline.training import plot_crossval
from solver.constraints import (DEFAULT_POINT_WEIGHTS, ConstraintSet, Distance, PinholeCamera,
                                PointKeyFrames, PointPosition, Projection)
from solver.crossval import crossvalidate_points
from solver.model import TrainingSettings
from solver.point_synthesis import interpolate_point_keys, solve_per_frame, synthesise_points
from solver.resample import resample_points
from solver.rigid import head_from_world

FPS, WINDOW = 30.0, 120
TRACK_POINTS = ("Mouth_Lend", "Mouth_Rend", "Mouth_Up", "Mouth_Down", "Leyebrow_M",
                "Reyebrow_M")
DISTANCES = (("Mouth_Lend", "Mouth_Rend"), ("Mouth_Up", "Mouth_Down"),
             ("Leye_Up", "Leye_Down"), ("Reye_Up", "Reye_Down"))
SCENARIOS = ("a_keys3_track1", "b_proj6_at3", "c_tracks6", "d_distances", "e_keys15")
#: Frames between the key frames of scenario (e).
KEY_SPACING = 15
#: Camera of scenario (b): 1000 px focal length, 0.5 m in front of the face.
FOCAL_PX, CAMERA_DISTANCE_M = 1000.0, 0.5
#: The spectral radii the inner selection chooses from (None: the dynamics as learned).
RADII = (0.6, 0.7, 0.8, 0.9, 0.95, 1.0, None)
#: The product default radius, picked on this benchmark's own test windows: reported beside
#: the honest choice (method `TUNED_METHOD`), not as a held-out result.
TUNED_RADIUS = 0.9
TUNED_METHOD = "map-0.9-tuned"
#: Windows of each inner held-out take the selection reconstructs (evenly spread).
INNER_WINDOWS_PER_TAKE = 2
#: The Figure 2 plot's one panel: (result field, axis label).
FIG2_PANELS = (("error_mm", "mm / point / frame"),)


def frontal_camera(neutral: np.ndarray) -> PinholeCamera:
    """Looks at the neutral face's centroid along -z (the face looks along +z), image y down:
    world2cam = rotation by 180 degrees about x."""
    rot = np.diag([1.0, -1.0, -1.0])
    centre = neutral.mean(axis=0) + np.array([0.0, 0.0, CAMERA_DISTANCE_M])
    k = np.array([[FOCAL_PX, 0, 320.0], [0, FOCAL_PX, 240.0], [0, 0, 1]])
    return PinholeCamera(k, rot, -rot @ centre)


def project(cam: PinholeCamera, points: np.ndarray) -> np.ndarray:
    h = (points @ cam.world2cam_rot.T + cam.world2cam_t_m) @ cam.intrinsics.T
    return h[..., :2] / h[..., 2:3]


def scenario(name: str, truth: np.ndarray, layout, weights: dict) -> ConstraintSet:
    t = len(truth)
    keys = np.array([0, t // 2, t - 1])
    idx = layout.index
    every = np.arange(t)
    zero = np.zeros(3)
    if name == "a_keys3_track1":
        p = idx("Mouth_Lend")
        return ConstraintSet(t, FPS, keyframes=PointKeyFrames(keys, truth[keys],
                                                              weights["keyframe"]),
                             positions=(PointPosition(p, zero, every, truth[:, p],
                                                      weights["position"]),))
    if name == "b_proj6_at3":
        cam = frontal_camera(layout.neutral_head_m)
        return ConstraintSet(t, FPS, projections=tuple(
            Projection(idx(n), zero, cam, keys, project(cam, truth[keys, idx(n)]),
                       weights["projection"]) for n in TRACK_POINTS))
    if name == "c_tracks6":
        return ConstraintSet(t, FPS, positions=tuple(
            PointPosition(idx(n), zero, every, truth[:, idx(n)], weights["position"])
            for n in TRACK_POINTS))
    if name == "e_keys15":
        every_15 = np.unique(np.append(np.arange(0, t, KEY_SPACING), t - 1))
        return ConstraintSet(t, FPS, keyframes=PointKeyFrames(every_15, truth[every_15],
                                                              weights["keyframe"]))
    if name == "d_distances":
        return ConstraintSet(t, FPS, distances=tuple(
            Distance(idx(a), zero, idx(b), zero, every,
                     np.linalg.norm(truth[:, idx(a)] - truth[:, idx(b)], axis=1),
                     weights["distance"]) for a, b in DISTANCES))
    raise ValueError(name)


def error_mm(points: np.ndarray, truth: np.ndarray) -> float:
    return float(1000.0 * np.mean(np.linalg.norm(points - truth, axis=-1)))


def held_out_windows(path, layout, whole: bool = False) -> list[np.ndarray]:
    """The held-out take at FPS, aligned to the model's neutral frame, cut into windows (or
    whole)."""
    track = read_point_file(path)
    perm = [track.labels.index(n) for n in layout.names]
    world = resample_points(track.positions_world_m[:, perm], track.fps, FPS)
    head, _, _ = head_from_world(world, layout.neutral_head_m, layout.alignment)
    if whole:
        return [head]
    return [head[s:s + WINDOW] for s in range(0, len(head) - WINDOW + 1, WINDOW)
            if np.all(np.isfinite(head[s:s + WINDOW]))]


def radius_name(radius: float | None) -> str:
    return "none" if radius is None else f"{radius:g}"


def spread(items: list, count: int) -> list:
    """``count`` items evenly spread over the list, first and last included (all if fewer)."""
    if len(items) <= count:
        return list(items)
    return [items[i] for i in np.linspace(0, len(items) - 1, count).round().astype(int)]


def map_rows(model, windows, weights: dict, base: dict, method: str,
             scenarios=SCENARIOS) -> list[dict]:
    """MAP reconstruction of every window (T, P, 3) in every scenario: one row each."""
    rows = []
    for w, truth in enumerate(windows):
        for name in scenarios:
            res = synthesise_points(model, scenario(name, truth, model.layout, weights))
            rows.append({**base, "window": w, "scenario": name, "method": method,
                         "error_mm": error_mm(res.points_head_m, truth),
                         "seconds": res.seconds, "iterations": res.iterations})
    return rows


def baseline_rows(model, windows, weights: dict, base: dict, scenarios=SCENARIOS
                  ) -> list[dict]:
    """per-frame, mean-face and (with key frames) interp rows of every window and scenario."""
    rows = []
    mean_face = model.pca.mean.reshape(1, -1, 3)
    for w, truth in enumerate(windows):
        for name in scenarios:
            cs = scenario(name, truth, model.layout, weights)
            at = {**base, "window": w, "scenario": name}
            res = solve_per_frame(model, cs)
            rows.append({**at, "method": "per-frame", "error_mm": error_mm(
                res.points_head_m, truth), "seconds": res.seconds})
            rows.append({**at, "method": "mean-face", "error_mm": error_mm(
                np.broadcast_to(mean_face, truth.shape), truth)})
            if cs.keyframes is not None:
                rows.append({**at, "method": "interp", "error_mm": error_mm(
                    interpolate_point_keys(cs.keyframes, len(truth)), truth)})
    return rows


def choose_radius(train_files: list, settings: TrainingSettings, weights: dict,
                  scenarios=SCENARIOS) -> dict:
    """The inner leave-one-take-out over ``train_files`` (module docstring): ``{"chosen",
    "validation_error_mm": {radius: mean}, "validation_by_scenario": {radius: {scenario:
    mean}}, "windows": {take: count}}``."""
    rows, windows_used = [], {}
    for inner_held in train_files:
        inner_train = [f for f in train_files if f != inner_held]
        windows = None
        for radius in RADII:
            model = train_point_model(inner_train, settings, max_spectral_radius=radius)
            if windows is None:
                windows = spread(held_out_windows(inner_held, model.layout),
                                 INNER_WINDOWS_PER_TAKE)
                windows_used[inner_held.stem] = len(windows)
            rows += map_rows(model, windows, weights, {"take": inner_held.stem},
                             radius_name(radius), scenarios)
    by_radius = {radius_name(r): [row for row in rows if row["method"] == radius_name(r)]
                 for r in RADII}
    mean = {name: float(np.mean([row["error_mm"] for row in sel]))
            for name, sel in by_radius.items()}
    by_scenario = {name: {s: float(np.mean([row["error_mm"] for row in sel
                                            if row["scenario"] == s])) for s in scenarios}
                   for name, sel in by_radius.items()}
    chosen = min(RADII, key=lambda r: mean[radius_name(r)])
    return {"chosen": chosen, "validation_error_mm": mean,
            "validation_by_scenario": by_scenario, "windows": windows_used}


def figure2(files: list, settings: TrainingSettings) -> dict:
    """`solver.crossval.crossvalidate_points` over the leave-one-take-out folds."""
    folds = []
    for held in files:
        layout, train_clips = load_point_clips([f for f in files if f != held], FPS)
        test = held_out_windows(held, layout, whole=True)
        folds.append(([c.points_head_m.reshape(len(c.points_head_m), -1) for c in train_clips],
                      [y.reshape(len(y), -1) for y in test]))
    return crossvalidate_points(folds, (1, 2, 3), settings)


def main() -> None:
    def extra(parser):
        parser.add_argument("--scenarios", default=",".join(SCENARIOS),
                            help="comma-separated subset of " + ", ".join(SCENARIOS))
    args = bench_arguments(__doc__, "face", extra)
    scenarios = tuple(args.scenarios.split(","))
    unknown = set(scenarios) - set(SCENARIOS)
    if unknown:
        raise SystemExit(f"bench_face: unknown scenarios {sorted(unknown)}")
    files = sorted((args.shared / "face").glob("animface_*.csv"))
    settings = TrainingSettings(fps=FPS, order=2, num_controls=1, num_components=1)
    weights = dict(DEFAULT_POINT_WEIGHTS)
    rows, selection = [], []
    start_all = time.perf_counter()
    with threadpool_limits(1):
        for held in files:
            train = [f for f in files if f != held]
            start = time.perf_counter()
            chosen = choose_radius(train, settings, weights, scenarios)
            select_s = time.perf_counter() - start
            selection.append({"held_out": held.stem, **chosen, "seconds": select_s})
            picked = train_point_model(train, settings, max_spectral_radius=chosen["chosen"])
            windows = held_out_windows(held, picked.layout)
            base = {"take": held.stem}
            rows += map_rows(picked, windows, weights, base, "map", scenarios)
            if chosen["chosen"] == TUNED_RADIUS:                        # the same model
                rows += [{**r, "method": TUNED_METHOD} for r in rows
                         if r["method"] == "map" and r["take"] == held.stem]
            else:
                tuned = train_point_model(train, settings, max_spectral_radius=TUNED_RADIUS)
                rows += map_rows(tuned, windows, weights, base, TUNED_METHOD, scenarios)
            rows += baseline_rows(picked, windows, weights, base, scenarios)
            print(f"held out {held.stem}: radius {radius_name(chosen['chosen'])} chosen in "
                  f"{select_s:.0f} s (inner mean MAP mm: " + ", ".join(
                      f"{k} {v:.2f}" for k, v in chosen["validation_error_mm"].items())
                  + f"), learned radius {picked.training['learned_spectral_radius']:.3f}, "
                  f"dx={picked.num_states}, {len(windows)} windows", flush=True)
        summary = summarise(rows, {"scenario": list(scenarios),
                                   "method": ["map", TUNED_METHOD, "per-frame", "interp",
                                              "mean-face"]},
                            ("error_mm", "seconds", "iterations"))
        print_summary(summary)
        fig2 = figure2(files, settings)
    for m in (1, 2, 3):
        cells = [r for r in fig2["results"] if r["order"] == m]
        print(f"fig2 m={m}: " + " ".join(f"du={r['controls']}:{r['error_mm']:.3f}"
                                         for r in cells if r["controls"] in (0, 1, 2, 4, 8,
                                                                            16, fig2["dx"])))
    write_report(args.out, {"fps": FPS, "window": WINDOW, "settings": settings.__dict__,
                            "weights": weights, "radii": [radius_name(r) for r in RADII],
                            "inner_windows_per_take": INNER_WINDOWS_PER_TAKE,
                            "default_radius": POINT_MAX_SPECTRAL_RADIUS,
                            "tuned_radius": TUNED_RADIUS,
                            "selection": [{**s, "chosen": radius_name(s["chosen"])}
                                          for s in selection],
                            "summary": summary, "rows": rows, "figure2": fig2})
    plot = args.out.with_name(f"{args.out.stem}_fig2.png")
    plot_crossval(fig2, (1, 2, 3), plot, f"faces: leave-one-take-out over {len(files)} "
                  "AnimFace takes", panels=FIG2_PANELS)
    print(f"wrote {plot}; {time.perf_counter() - start_all:.0f} s in all")


if __name__ == "__main__":
    main()
