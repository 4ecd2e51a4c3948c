"""Stereo marker path (issue 7): synthetic stereo images -> labelled markers -> live solve.

    .venv/bin/python -m bench.cameras.bench_capture [--segments 24]
        [--out bench/results/capture.json]

The rig (`capture.synthetic_rig`): the bundled take (`recordings/takes/cmu_05_01.bvh`, 30 fps)
with the CMU 41-marker set, two 640x480 cameras (f = 600 px, 1 m baseline, 3 m from the
volume's centre, 60 degrees off the performer's facing). The 5 s walk covers 4.4 m, more than a
640x480 view at 3 m holds, so it is cut into overlapping segments of `SEGMENT_FRAMES` frames
(``--segments``, evenly spaced over the walk), each a take of its own: 0.5 s of rest pose, a
1 s blend into the walk (the walk already playing), then the walk; the cameras are placed on
each segment's volume, and segment k renders with the rig's seed + k (its own noise, ghosts
and static reflections).
Conditions: ``clean`` (sharp spots, no noise, no occlusion, no ghosts) and ``damaged``
(`RigSettings.damaged`: blur 0.7 px, noise 3 grey levels, occlusion by the body, 3 random
ghost spots per view and frame, 2 static reflections).

Labelling modes: ``own`` (the labeller's own predictions: constant velocity, neighbours for
lost markers) and ``solver`` (the live solver's markers of the newest frame solved,
extrapolated one frame at constant velocity, as predictions: the live path's
`runtime.live.body_following.MarkerPredictor`; the labeller's own where the solver has none
yet).

Metrics per condition and mode, over all frames after the rest pose's bootstrap:
marker_rms_mm
    RMS 3D error of the correctly labelled markers (ground truth of that marker).
label_accuracy
    correctly labelled / labelled markers; a label is correct when its point's nearest
    ground-truth marker is that marker, within 2 cm (a ghost given a label is wrong).
recall
    labelled / markers visible in both views (merged blobs, rejected as not round, and
    lost tracks make up the rest).
ghosts_per_frame
    triangulated points left unlabelled.
ms_per_pair
    detect + match + triangulate + label, per frame pair (``time.perf_counter_ns`` around
    `StereoMarkerPipeline.process`, one BLAS thread, the garbage collector as the live path
    sets it: `capture.pair_source.settle_garbage_collector`, the heap as `pantomap live` keeps
    it: `runtime.live.heap`) over every frame of every
    segment, the rest pose's included: median, p99 and max; rendering and the solver are not
    timed. ``ms_heading_search`` (median, max): the labeller's bootstrap frames, on each of which
    it fits the rest pose from scratch over every heading (`FrameStats.bootstrapping`),
    reported apart but counted in the p99 and max too. ``ms_<stage>``: median, p99 and max of
    detection (+ undistortion), matching (+ triangulation) and labelling. ``ms_cpu_per_pair``
    (median, p99, max): the thread's processor time of the same calls
    (``time.thread_time_ns``), which a busy machine inflates far less than the wall time;
    ``load_average`` (1 min) before and after the run says how busy it was.
joint_cm
    end to end: the labelled frames through `solver.horizon.RecedingHorizon` (default
    model `runtime/data/default_model.npz`, default `HorizonSettings`), mean joint-position
    error over the 31 joints against the BVH, over the frames that are the BVH's own (after
    the blend); ``joint_cm_truth_markers`` is the same solver on the ground-truth markers
    visible in both views (the solver's share of the error).

``--placement-error-m E`` renders the markers as a performer wears them, each moved from the
marker set's offset by a fixed random error (E per axis); ``--calibrate-markers`` then measures
the offsets on each segment's rest-pose frames (`measured_marker_set`) and labels and solves
with the measured set, as ``pantomap calibrate markers`` and then ``live --markers MINE.toml``
do; ``--calibrate-in-take`` measures them on those frames as the take runs and goes on with
them, as ``live --calibrate-markers`` does (`run_take`).

Targets (issue 7), printed beside the numbers and stored; nothing is tuned to them:
<= 2 mm RMS, >= 99 % labels right, <= 5 ms per frame pair on one core.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from bench.common import bench_arguments, write_report
from capture.pair_source import settle_garbage_collector
from capture.stereo_pipeline import StereoMarkerPipeline, StereoSettings
from capture.synthetic_rig import RigSettings, render_views, take_from_motion
from runtime.formats.bvh import load_bvh_motion
from runtime.cameras.calibrate_markers import measure_marker_set
from runtime.live.body_following import MarkerPredictor
from runtime.live.heap import keep_freed_memory
from runtime.types.marker_set import load_marker_set
from solver.horizon import RecedingHorizon
from solver.kinematics import forward_kinematics
from solver.model_file import load_model
from solver.pose import motion_from_features

REPO = Path(__file__).resolve().parents[2]
TAKE = REPO / "recordings" / "takes" / "cmu_05_01.bvh"
MARKERS = REPO / "recordings" / "markersets" / "cmu41.toml"
MODEL = REPO / "runtime" / "data" / "default_model.npz"
SEGMENT_FRAMES = 90
CORRECT_WITHIN_M = 0.02
TARGETS = {"marker_rms_mm": 2.0, "label_accuracy": 0.99, "ms_per_pair": 5.0}
PLACEMENT_SEED = 7
#: ``--calibrate-in-take``: the labeller's bootstrap, shorter than the rest pose (`run_take`).
IN_TAKE_BOOTSTRAP_S = 0.25


def _extra(parser):
    parser.add_argument("--segments", type=int, default=24,
                        help="overlapping segments of the take (default 24)")
    parser.add_argument("--placement-error-m", type=float, default=0.0,
                        help="std (m, per axis) of a fixed random error of each marker's "
                             "placement on the body against the marker set (default 0)")
    calibrate = parser.add_mutually_exclusive_group()
    calibrate.add_argument("--calibrate-markers", action="store_true",
                           help="measure the offsets on each segment's rest pose first "
                                "(`measured_marker_set`) and label and solve with them")
    calibrate.add_argument("--calibrate-in-take", action="store_true",
                           help="measure them on the rest pose's frames as the take runs, as "
                                "live --calibrate-markers does (`run_take`)")


def placed_markers(marker_set, error_m: float, seed: int = PLACEMENT_SEED):
    """The marker set as a performer wears it: every offset moved by a fixed random vector
    (``error_m`` std per axis). The rig renders these; the pipeline and solver keep the
    nominal set."""
    if error_m <= 0:
        return marker_set
    rng = np.random.default_rng(seed)
    return replace(marker_set, offsets_m=marker_set.offsets_m
                   + rng.normal(0.0, error_m, marker_set.offsets_m.shape))


def _segments(num_frames: int, count: int) -> list[tuple[int, int]]:
    length = min(SEGMENT_FRAMES, num_frames)
    starts = np.linspace(0, num_frames - length, max(count, 1)).round().astype(int)
    return [(int(s), int(s) + length) for s in starts]


def _joints_world(motion) -> np.ndarray:
    return forward_kinematics(motion.skeleton.parents, motion.rot_local, motion.pos_local_m)[1]


def _pipeline(take, marker_set, skeleton, bootstrap_s: float | None = None
              ) -> StereoMarkerPipeline:
    """The pipeline of the rig's cameras; ``bootstrap_s``: the labeller's bootstrap, if not
    its default."""
    settings = StereoSettings()
    if bootstrap_s is not None:
        settings = replace(settings, labeller=replace(settings.labeller,
                                                      bootstrap_s=bootstrap_s))
    return StereoMarkerPipeline.for_marker_set(*take.cameras, marker_set, skeleton, take.fps,
                                               settings)


def measured_marker_set(take, marker_set, skeleton):
    """The marker set with its offsets measured on the segment's rest-pose frames, labelled by
    the pipeline (`runtime.cameras.calibrate_markers.measure_marker_set`, as ``pantomap calibrate
    markers --source stereo:...`` does); the frames render as `run_take` renders them."""
    pipeline = _pipeline(take, marker_set, skeleton)
    rng = np.random.default_rng(take.settings.seed + 1)
    frames = []
    for i in range(int(round(take.settings.rest_s * take.fps))):
        images, _ = render_views(take, i, rng)
        frames.append(pipeline.process(images[0], images[1], int(take.timestamps_ns[i]), i))
    return measure_marker_set(marker_set, skeleton, frames, "the rig",
                              take.settings.rest_s)[0]


def _horizons(model, skeleton, marker_set, fps) -> tuple[RecedingHorizon, RecedingHorizon]:
    """The live solver of the labelled markers, and the same solver of the truth's."""
    return tuple(RecedingHorizon.for_marker_set(model, skeleton, marker_set, fps)
                 for _ in range(2))


def run_take(take, marker_set, skeleton, model, mode: str, in_take: bool = False) -> dict:
    """One segment through the pipeline (and the solver); per-frame arrays for the metrics.
    ``in_take``: as ``pantomap live --calibrate-markers`` does, the offsets are measured on
    the rest pose's frames the pipeline has just labelled with ``marker_set``, the pipeline
    labels the rest of the take with the measured set (`StereoMarkerPipeline.use_marker_set`),
    and the solver, made with it, then solves every frame from the first. The labeller's
    bootstrap is over by then, as with the command's defaults (1 s of the rest pose against a
    0.5 s bootstrap): it takes `IN_TAKE_BOOTSTRAP_S` of the rest pose's 0.5 s, and the metrics
    leave out all of the rest pose's frames."""
    pipeline = _pipeline(take, marker_set, skeleton, IN_TAKE_BOOTSTRAP_S if in_take else None)
    horizons = None if in_take else _horizons(model, skeleton, marker_set, take.fps)
    rest_frames = int(round(take.settings.rest_s * take.fps))
    rng = np.random.default_rng(take.settings.seed + 1)
    rows, features, truth_features = [], [], []
    unsolved, head = [], []
    predictor = MarkerPredictor()               # as `pantomap live` follows the body
    settle_garbage_collector()                  # as a camera source before its first frame
    keep_freed_memory()                         # as `pantomap live` does
    for i in range(take.num_frames):
        images, visible = render_views(take, i, rng)
        predicted = predictor() if mode == "solver" else None
        frame = pipeline.process(images[0], images[1], int(take.timestamps_ns[i]), i,
                                 predicted)
        stats = pipeline.last_stats
        truth = take.markers_world_m[i]
        both = visible[0] & visible[1]
        positions = frame.positions_world_m
        seen = frame.observed()
        d = np.linalg.norm(positions[:, None] - truth[None], axis=2)
        d = np.where(np.isnan(d), np.inf, d)
        nearest = np.argmin(d, axis=1)
        own = d[np.arange(len(truth)), np.arange(len(truth))]
        correct = seen & (nearest == np.arange(len(truth))) & (own < CORRECT_WITHIN_M)
        rows.append({"bootstrapping": stats.bootstrapping or (in_take and i < rest_frames),
                     "labelled": int(seen.sum()),
                     "correct": int(correct.sum()), "visible_both": int(both.sum()),
                     "errors_m": own[correct], "ghosts": stats.ghosts,
                     "heading_search": stats.bootstrapping, "ns": stats.ns_total,
                     "ns_cpu": stats.ns_cpu, "ns_detect": stats.ns_detect,
                     "ns_match": stats.ns_match, "ns_label": stats.ns_label})
        unsolved.append((positions, np.where(both[:, None], truth, np.nan)))
        if horizons is None:
            head.append(frame)
            if len(head) < rest_frames:
                continue
            marker_set = measure_marker_set(marker_set, skeleton, head, "the rig",
                                            take.settings.rest_s)[0]
            pipeline.use_marker_set(marker_set, skeleton)
            horizons = _horizons(model, skeleton, marker_set, take.fps)
        horizon, truth_horizon = horizons
        for labelled, truth_seen in unsolved:
            pose = horizon.step(labelled)
            features.append(pose)
            truth_features.append(truth_horizon.step(truth_seen))
        unsolved = []
        predictor.update(horizon.newest_markers_world_m())
    truth_joints = _joints_world(take.motion)[take.lead_frames:]
    out = {"rows": rows}
    for key, feats in (("joint_cm", features), ("joint_cm_truth_markers", truth_features)):
        joints = np.concatenate([_joints_world(motion_from_features(horizon.layout, f,
                                                                    take.fps))
                                 for f in feats[take.lead_frames:]])
        out[key] = float(100 * np.mean(np.linalg.norm(joints - truth_joints, axis=2)))
    return out


def _ms(rows: list[dict], key: str) -> np.ndarray:
    return 1e-6 * np.array([r[key] for r in rows], dtype=float)


def _spread(name: str, ms: np.ndarray) -> dict:
    """``name``: the median of ``ms``, ``name_p99`` and ``name_max`` (NaN when empty)."""
    if not len(ms):
        ms = np.array([np.nan])
    return {name: float(np.median(ms)), f"{name}_p99": float(np.percentile(ms, 99)),
            f"{name}_max": float(np.max(ms))}


def timing_summary(rows: list[dict]) -> dict:
    """Milliseconds per frame pair over all ``rows`` (every frame, the heading search's too),
    the heading-search frames apart, processor time, and each stage (module docstring)."""
    search = [r for r in rows if r["heading_search"]]
    out = {"timed_frames": len(rows), **_spread("ms_per_pair", _ms(rows, "ns")),
           "ms_per_pair_mean": float(np.mean(_ms(rows, "ns"))),
           "heading_search_frames": len(search),
           **_spread("ms_heading_search", _ms(search, "ns")),
           **_spread("ms_cpu_per_pair", _ms(rows, "ns_cpu"))}
    for stage in ("detect", "match", "label"):
        out.update(_spread(f"ms_{stage}", _ms(rows, f"ns_{stage}")))
    return out


def summarise_runs(runs: list[dict]) -> dict:
    every = [r for run in runs for r in run["rows"]]
    rows = [r for r in every if not r["bootstrapping"]]
    errors = np.concatenate([r["errors_m"] for r in rows])
    labelled = sum(r["labelled"] for r in rows)
    return {
        "frames": len(rows),
        "marker_rms_mm": float(1e3 * np.sqrt(np.mean(errors ** 2))),
        "marker_median_mm": float(1e3 * np.median(errors)),
        "label_accuracy": sum(r["correct"] for r in rows) / max(labelled, 1),
        "recall": labelled / max(sum(r["visible_both"] for r in rows), 1),
        "ghosts_per_frame": float(np.mean([r["ghosts"] for r in rows])),
        **timing_summary(every),
        "joint_cm": float(np.mean([run["joint_cm"] for run in runs])),
        "joint_cm_truth_markers": float(np.mean([run["joint_cm_truth_markers"]
                                                 for run in runs])),
    }


def main() -> None:
    args = bench_arguments(__doc__, "capture", _extra)
    motion, _, _ = load_bvh_motion(TAKE)
    skeleton = motion.skeleton
    marker_set = load_marker_set(MARKERS, skeleton)
    model = load_model(MODEL)
    results = []
    load_before = os.getloadavg()[0]
    start = time.perf_counter()
    with threadpool_limits(1):
        for condition in ("clean", "damaged"):
            base = RigSettings()
            settings = base if condition == "clean" else base.damaged()
            worn = placed_markers(marker_set, args.placement_error_m)
            takes = [take_from_motion(motion.frames(a, b), worn,
                                      replace(settings, seed=settings.seed + k))
                     for k, (a, b) in enumerate(_segments(motion.num_frames, args.segments))]
            sets = [measured_marker_set(t, marker_set, skeleton) if args.calibrate_markers
                    else marker_set for t in takes]
            for mode in ("own", "solver"):
                runs = [run_take(t, m, skeleton, model, mode, args.calibrate_in_take)
                        for t, m in zip(takes, sets)]
                summary = {"condition": condition, "labelling": mode, **summarise_runs(runs)}
                results.append(summary)
                print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                               for k, v in summary.items()))
    load = (load_before, os.getloadavg()[0])
    print(f"targets: {TARGETS} ({time.perf_counter() - start:.0f} s, load average "
          f"{load[0]:.1f} -> {load[1]:.1f})")
    write_report(args.out, {"take": str(TAKE.relative_to(REPO)), "load_average": load,
                            "marker_set": str(MARKERS.relative_to(REPO)),
                            "placement_error_m": args.placement_error_m,
                            "calibrate_markers": args.calibrate_markers,
                            "calibrate_in_take": args.calibrate_in_take,
                            "segments": _segments(motion.num_frames, args.segments),
                            "rig": {k: v for k, v in vars(RigSettings()).items()},
                            "targets": TARGETS, "results": results})


if __name__ == "__main__":
    main()
