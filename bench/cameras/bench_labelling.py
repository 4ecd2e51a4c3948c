"""Two-camera labelling through merges and occlusions (issue 19): held-out walks rendered
side-on, so the feet cross and the hands pass the hips in both views.

    PANTOMAP_FOLD_CACHE=/tmp/foldcache .venv/bin/python -m bench.cameras.bench_labelling
        [--shared ../shared/mocap] [--segments-per-subject 6] [--modes triangulate,live]
        [--truth-noise-m 0] [--seeds 0] [--out bench/results/labelling.json]

Takes. Leave-subject-out as `bench.live.bench_live`: every subject with walks in
``../shared/mocap/body/cmu31/walk`` in turn is held out, its fold's model trained on the
others (`bench.bandai_walks.train_fold`, cached under ``PANTOMAP_FOLD_CACHE``). Its walks
give up to ``--segments-per-subject`` segments of `SEGMENT_FRAMES` frames in all (HDM05's
walks are 54-77 frames long), each a take of the synthetic rig (`capture.synthetic_rig`):
`REST_S` of the rest pose, a second's blend into the walk, then the walk; the performer's own
skeleton and both marker sets (`bench.live.live_markers.MARKER_SETS`: six joint centres, the 41
CMU markers).

The rig (`RIG`): two 640x480 cameras 4 m from the volume, 1.5 m apart, looking at the walk
from the performer's side (90 degrees off the facing), where the legs and the arms pass each
other in every step. Each view is rendered on its own (`capture.synthetic_rig.render_views`).
Conditions: ``clean`` and ``jitter`` (every marker's spot drawn 1 px off its projection, per
image axis, afresh per view and frame: a blob's centroid noise). ``--seeds 0,100,200``
renders every take again with the rig's seeds shifted by each offset (its noise drawn
afresh) and pools the figures, printing each offset's beside: one take that goes wrong moves
a condition's figures by points (BENCHMARKS.md, issue 19, session 19).

Modes:
``triangulate``
    what ``pantomap triangulate`` does (`runtime.cameras.triangulate.triangulated_frames` of a
    `capture.pair_source.MarkerFrameSource` over the rig's image pairs, following the body
    of the fold's model as the command follows the bundled one's).
``live``
    what ``pantomap live --source stereo:...`` does: the pipeline follows the live solver's
    predicted markers (`runtime.live.body_following.MarkerPredictor` over a
    `solver.horizon.RecedingHorizon` of the fold's model, default settings, updated after
    each frame as `runtime.live.session.run_live` does).
``truth``
    not a product mode but a yardstick: the pipeline is given the take's true markers of each
    pair as the body's prediction (`TruthPredictor`), plus white noise of
    ``--truth-noise-m`` per axis: what the labeller makes of a body that good.

Metrics, over the frames after the rest pose (`REST_S`), whether the labeller's bootstrap is
over or not (a take whose bootstrap never succeeds labels nothing, and counts so; before
session 15 such takes were left out, half of the dense set's):
labels_right
    correctly labelled / labelled; a label is right when its point's nearest true marker is
    that marker, within `CORRECT_WITHIN_M` plus three times the depth error the jitter alone
    gives (`depth_noise_m`: 2.5 cm at 1 px on this rig, so 3 mm RMS is out of any labeller's
    reach there; the figure is printed beside).
present
    labelled / the marker-frames that are clear: drawn in both views, and no other drawn
    marker within `CLEAR_PX` of it in either view (a marker in a merged blob cannot be found;
    one clear of every other can). ``present_all``: labelled / drawn in both views.
merged_share
    of the marker-frames drawn in both views, those with another marker within `MERGE_PX` in
    one view at least (their spots touch): how often the rig forces a merge.
rms_mm, median_mm
    3D error of the right labels against their true markers.
lost_runs
    runs of `LOST_RUN_FRAMES` or more consecutive clear frames in which a marker stayed
    unlabelled (a marker lost and never found again).
cpu_ms_per_pair
    the pipeline's thread processor time per frame pair (detect, match, label;
    `capture.stereo_pipeline.FrameStats.ns_cpu`), median and p99; the solver not counted.
body_labelled_median_mm, body_labelled_p90_mm, body_unlabelled_median_mm, body_unlabelled_p90_mm
    how far the body's prediction the labeller was given lies from the truth (3D, median and
    90th percentile), over the markers drawn in both views that it labelled, and that it did
    not (printed as ``body mm``, labelled then unlabelled, median/p90). Before session 21
    the ``truth`` mode's column was a frame late (the next pair's prediction against this
    pair's truth); its labels were not.
wrong_own, wrong_pair, wrong_swap, missed_refused, missed_taken, missed_unpaired
    why (`label_causes`, by which markers' spots each blob holds): the wrong labels as shares
    of the labels given, whose point is the marker's own blobs (the triangulation's noise
    put it nearer another marker), one blob of its own (a wrong correspondence), or another
    marker's; the clear marker-frames left unlabelled as shares of the clear ones, while a
    point of the marker's own blobs lay free (the labeller refused it), was another's, or
    was never made (the correspondence did not pair its blobs).

Targets (issue 19), printed beside the figures: >= 99 % labels right and >= 95 % present on
both marker sets, RMS <= 3 mm and median <= 2 mm, <= 5 ms of processor time per frame pair
for the dense set.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from threadpoolctl import threadpool_limits

from bench.bandai_walks import train_fold
from bench.common import bench_arguments, write_report
from bench.live.live_markers import MARKER_SETS
from capture.pair_source import MarkerFrameSource
from capture.raw_recording import ImagePair
from capture.stereo_pipeline import StereoMarkerPipeline
from capture.synthetic_rig import RigSettings, render_views, take_from_motion
from capture.triangulation import reproject
from runtime.types.marker_set import load_marker_set
from runtime.offline.training import load_clips
from solver.model import TrainingSettings

FPS = 30.0
SEGMENT_FRAMES = 54
REST_S = 0.7
RIG = RigSettings(distance_m=4.0, baseline_m=1.5, view_azimuth_deg=90.0, rest_s=REST_S)
CONDITIONS = {"clean": RIG, "jitter": replace(RIG, spot_jitter_px=1.0)}
CORRECT_WITHIN_M = 0.02


def depth_noise_m(rig: RigSettings) -> float:
    """The depth error (m, one standard deviation) that the rig's spot jitter alone gives a
    point at the rig's distance: ``z^2 sqrt(2) sigma_px / (f b)`` (the disparity's noise
    is both views')."""
    return rig.distance_m ** 2 * np.sqrt(2.0) * rig.spot_jitter_px / (rig.focal_px
                                                                      * rig.baseline_m)


#: Two spots this close (pixels) touch: twice the rig's spot radius at its distance.
MERGE_PX = 2.0 * RIG.marker_radius_px
#: A marker with no other within this (pixels, four spot radii) in either view is clear.
CLEAR_PX = 4.0 * RIG.marker_radius_px
LOST_RUN_FRAMES = 10
TARGETS = {"labels_right": 0.99, "present": 0.95, "rms_mm": 3.0, "median_mm": 2.0,
           "cpu_ms_per_pair_dense": 5.0}
MODES = ("triangulate", "live", "truth")


def _extra(parser):
    parser.add_argument("--segments-per-subject", type=int, default=6)
    parser.add_argument("--modes", default="triangulate,live",
                        help=f"comma-separated, of {', '.join(MODES)}")
    parser.add_argument("--truth-noise-m", type=float, default=0.0,
                        help="mode truth: white noise (m, per axis) on the true markers")
    parser.add_argument("--seeds", default="0",
                        help="comma-separated offsets of the rig's seeds: every take again "
                        "with its noise drawn afresh per offset, the figures pooled")


def segments(motion, count: int) -> list:
    """Up to ``count`` consecutive segments of `SEGMENT_FRAMES` frames of ``motion``."""
    n = min(count, motion.num_frames // SEGMENT_FRAMES)
    return [motion.frames(k * SEGMENT_FRAMES, (k + 1) * SEGMENT_FRAMES) for k in range(n)]


def projected_px(take, frame: int) -> np.ndarray:
    """(2, M, 2) every marker's pixel in each view."""
    return np.stack([cam.project(take.markers_world_m[frame]) for cam in take.cameras])


def nearest_other_px(pixels: np.ndarray, drawn: np.ndarray) -> np.ndarray:
    """(2, M) each marker's distance (px) to the nearest other marker drawn in the same view."""
    d = np.linalg.norm(pixels[:, :, None] - pixels[:, None], axis=-1)       # (2, M, M)
    m = pixels.shape[1]
    d[:, np.arange(m), np.arange(m)] = np.inf
    d = np.where(drawn[:, None, :], d, np.inf)
    return d.min(axis=2)


class RigPairs:
    """The rig's take as a pair source (`capture.raw_recording.ImagePair`, each view rendered
    on its own); ``drawn[i]``: the (2, M) markers drawn in each view of pair i; ``index``: the
    pair last rendered."""

    def __init__(self, take):
        self.take, self.drawn, self.index = take, {}, -1
        self._rng = np.random.default_rng(take.settings.seed + 1)

    def __iter__(self):
        for i in range(self.take.num_frames):
            self.index = i
            images, self.drawn[i] = render_views(self.take, i, self._rng)
            yield ImagePair(int(self.take.timestamps_ns[i]), i, images[0], images[1])

    def close(self) -> None:
        pass


class TruthPredictor:
    """The body's prediction of a solver that knew the truth (mode ``truth``): the take's
    true markers at the pair being labelled (``pairs.index``), plus white noise of
    ``noise_m`` per axis."""

    def __init__(self, take, pairs: RigPairs, noise_m: float):
        self.take, self.pairs, self.noise_m = take, pairs, float(noise_m)
        self._rng = np.random.default_rng(take.settings.seed + 2)

    def __call__(self) -> np.ndarray:
        truth = self.take.markers_world_m[self.pairs.index]
        return truth + self._rng.normal(0.0, self.noise_m, truth.shape)


def live_frames(source, model, skeleton, marker_set):
    """The source's frames labelled as ``pantomap live`` labels them: following the live
    solver's predicted markers, the solver made at the source's rate (module docstring)."""
    from runtime.live.body_following import body_followed_frames
    from solver.horizon import RecedingHorizon

    return body_followed_frames(source, RecedingHorizon.for_marker_set(
        model, skeleton, marker_set, source.fps))


def take_source(take, marker_set, skeleton) -> tuple["RigPairs", MarkerFrameSource]:
    """The take's frame pairs (`RigPairs`) and the camera source labelling them, as
    ``pantomap triangulate`` and ``live`` read a pair of videos."""
    pipeline = StereoMarkerPipeline.for_marker_set(*take.cameras, marker_set, skeleton,
                                                   take.fps)
    pairs = RigPairs(take)
    return pairs, MarkerFrameSource(pairs, pipeline)


def run_take(take, marker_set, skeleton, model, mode: str, truth_noise_m: float = 0.0
             ) -> list[dict]:
    """One take through the pipeline in ``mode`` (``truth_noise_m``: mode ``truth``'s); a row
    per frame after the bootstrap."""
    from runtime.cameras.triangulate import body_horizon, triangulated_frames

    within_m = CORRECT_WITHIN_M + 3.0 * depth_noise_m(take.settings)

    pairs, source = take_source(take, marker_set, skeleton)
    if mode == "truth":
        source.predictor = TruthPredictor(take, pairs, truth_noise_m)
        frames = iter(source)
    elif mode == "live":
        frames = live_frames(source, model, skeleton, marker_set)
    else:
        frames = triangulated_frames(source, body_horizon(model, skeleton, marker_set,
                                                          take.fps, "the rig"))
    rows = []
    lost_for = np.zeros(len(marker_set.names), dtype=int)
    lost_runs = 0
    for frame in frames:
        i = frame.index
        drawn = pairs.drawn.pop(i)
        stats = source.stats
        body = stats.predicted_world_m     # the body's prediction the labeller had for this pair
        if take.timestamps_ns[i] - take.timestamps_ns[0] < take.settings.rest_s * 1e9:
            continue
        truth = take.markers_world_m[i]
        both = drawn[0] & drawn[1]
        near = nearest_other_px(projected_px(take, i), drawn)
        clear = both & (near > CLEAR_PX).all(axis=0)
        merged = both & (near <= MERGE_PX).any(axis=0)
        positions = frame.positions_world_m
        seen = ~np.isnan(positions[:, 0])
        d = np.linalg.norm(positions[:, None] - truth[None], axis=2)
        d = np.where(np.isnan(d), np.inf, d)
        own = d[np.arange(len(truth)), np.arange(len(truth))]
        correct = seen & (np.argmin(d, axis=1) == np.arange(len(truth))) & (
            own < within_m)
        missing = clear & ~seen
        lost_for = np.where(missing, lost_for + 1, np.where(clear, 0, lost_for))
        lost_runs += int(np.sum(lost_for == LOST_RUN_FRAMES))
        body_m = (np.full(len(truth), np.nan) if body is None
                  else np.linalg.norm(body - truth, axis=1))
        causes = label_causes(stats, undistorted_px(take, i), drawn, correct, clear,
                              take.settings.spot_jitter_px)
        rows.append({**causes, "body_labelled_m": body_m[both & seen],
                     "body_unlabelled_m": body_m[both & ~seen],
                     "labelled": int(seen.sum()), "correct": int(correct.sum()),
                     "clear": int(clear.sum()), "clear_labelled": int((clear & seen).sum()),
                     "both": int(both.sum()), "both_labelled": int((both & seen).sum()),
                     "merged": int(merged.sum()), "errors_m": own[correct],
                     "ns_cpu": stats.ns_cpu, "lost_runs": 0})
    if rows:
        rows[-1]["lost_runs"] = lost_runs
    return rows


#: `label_causes`' counts: wrong labels, then clear markers left unlabelled
CAUSES = ("wrong_own", "wrong_pair", "wrong_swap", "missed_refused", "missed_taken",
          "missed_unpaired")


def undistorted_px(take, frame: int) -> np.ndarray:
    """(2, M, 2) every marker's undistorted pixel in each view (the blobs' frame)."""
    return np.stack([reproject(cam.projection, take.markers_world_m[frame])
                     for cam in take.cameras])


def blob_owners(blobs_px: np.ndarray, radii_px: np.ndarray, markers_px: np.ndarray,
                drawn: np.ndarray, jitter_px: float) -> np.ndarray:
    """(N, M) bool: the drawn markers each of a view's N blobs (undistorted centroids (N, 2)
    and radii (N,)) holds, their spots' centres (M, 2) within the blob's radius plus three
    times the spot jitter and half a pixel of rendering."""
    d = np.linalg.norm(blobs_px[:, None] - markers_px[None], axis=2)
    return drawn[None] & (d <= (radii_px + 3.0 * jitter_px + 0.5)[:, None])


def label_causes(stats, markers_px: np.ndarray, drawn: np.ndarray, correct: np.ndarray,
                 clear: np.ndarray, jitter_px: float) -> dict:
    """Why one frame's labels went wrong or missing, by the markers each blob holds
    (`blob_owners`; ``markers_px`` (2, M, 2) undistorted, ``drawn`` (2, M)), counts:

    wrong_own : a wrong label whose point is its marker's own blobs in both views (the
        triangulation's noise put it nearer another marker: no labeller's fault)
    wrong_pair : one of its blobs the marker's own, the other not (a wrong correspondence)
    wrong_swap : neither (another marker's point)
    missed_refused : a clear marker unlabelled while a point of its own blobs lay free
    missed_taken : ... while another marker had that point
    missed_unpaired : ... and no point was made of its own blobs"""
    owners = [blob_owners(stats.blobs_px[v], stats.blob_radii_px[v], markers_px[v],
                          drawn[v], jitter_px) for v in range(2)]
    pairs = stats.blobs_of_point
    of = stats.point_of_marker
    own = owners[0][pairs[:, 0]] & owners[1][pairs[:, 1]]                   # (P, M)
    half = owners[0][pairs[:, 0]] ^ owners[1][pairs[:, 1]]
    out = dict.fromkeys(CAUSES, 0)
    for m in np.flatnonzero((of >= 0) & ~correct):
        key = "wrong_own" if own[of[m], m] else "wrong_pair" if half[of[m], m] else "wrong_swap"
        out[key] += 1
    taken = np.zeros(len(pairs), dtype=bool)
    taken[of[of >= 0]] = True
    for m in np.flatnonzero(clear & (of < 0)):
        mine = own[:, m]
        out["missed_unpaired" if not mine.any() else "missed_taken" if taken[mine].any()
            else "missed_refused"] += 1
    return out


def summarise(rows: list[dict]) -> dict:
    total = {k: sum(r[k] for r in rows) for k in ("labelled", "correct", "clear",
                                                  "clear_labelled", "both", "both_labelled",
                                                  "merged", "lost_runs", *CAUSES)}
    errors = np.concatenate([r["errors_m"] for r in rows] + [np.full(0, np.nan)])
    if not len(errors):
        errors = np.array([np.nan])
    cpu_ms = 1e-6 * np.array([r["ns_cpu"] for r in rows] or [np.nan], dtype=float)
    body = {}
    for which in ("labelled", "unlabelled"):
        e = np.concatenate([r[f"body_{which}_m"] for r in rows] + [np.full(1, np.nan)])
        e = e[~np.isnan(e)]
        body[f"body_{which}_median_mm"] = float(1e3 * np.median(e)) if len(e) else float("nan")
        body[f"body_{which}_p90_mm"] = (float(1e3 * np.percentile(e, 90)) if len(e)
                                        else float("nan"))
    return {"frames": len(rows),
            "labels_right": total["correct"] / max(total["labelled"], 1),
            "present": total["clear_labelled"] / max(total["clear"], 1),
            "present_all": total["both_labelled"] / max(total["both"], 1),
            "merged_share": total["merged"] / max(total["both"], 1),
            "rms_mm": float(1e3 * np.sqrt(np.mean(errors ** 2))),
            "median_mm": float(1e3 * np.median(errors)),
            "lost_runs": total["lost_runs"],
            "cpu_ms_per_pair": float(np.median(cpu_ms)),
            "cpu_ms_per_pair_p99": float(np.percentile(cpu_ms, 99)), **body,
            **{c: total[c] / max(total["labelled" if c.startswith("wrong") else "clear"], 1)
               for c in CAUSES}}


class LabellingTake(NamedTuple):
    """One take of the benchmark (module docstring): the held-out subject, its segment, the
    marker set's name and the set on the performer's skeleton, the fold's model, the
    condition and the rendered take (`capture.synthetic_rig.take_from_motion`)."""

    subject: str
    segment: int
    set_name: str
    marker_set: object
    skeleton: object
    model: object
    condition: str
    take: object


def labelling_takes(shared, segments_per_subject: int, seed_offset: int = 0
                    ) -> Iterator[LabellingTake]:
    """Every take of the benchmark, subject by subject (each fold's model trained once), the
    rig's seeds (its spot jitter and image noise) shifted by ``seed_offset``."""
    clips = load_clips([shared / "body" / "cmu31"], FPS, quiet=True)
    walks = [c for c in clips if c.path.parent.name == "walk"]
    for subject in sorted({c.subject for c in walks}):
        model = train_fold([c for c in clips if c.subject != subject], TrainingSettings())
        own = [c for c in walks if c.subject == subject]
        pieces = [s for c in own for s in segments(c.motion, segments_per_subject)]
        for k, motion in enumerate(pieces[:segments_per_subject]):
            for set_name, path in MARKER_SETS.items():
                marker_set = load_marker_set(path, motion.skeleton)
                for condition, rig in CONDITIONS.items():
                    yield LabellingTake(subject, k, set_name, marker_set, motion.skeleton,
                                        model, condition,
                                        take_from_motion(motion, marker_set,
                                                         replace(rig, seed=k + seed_offset)))


def main() -> None:
    args = bench_arguments(__doc__, "labelling", _extra)
    modes = args.modes.split(",")
    if not set(modes) <= set(MODES):
        raise SystemExit(f"--modes: of {', '.join(MODES)}")
    started = time.perf_counter()
    load_before = os.getloadavg()[0]
    seeds = [int(x) for x in args.seeds.split(",")]
    rows, by_seed, subjects = {}, {}, set()
    with threadpool_limits(limits=1):
        takes = ((seed, t) for seed in seeds
                 for t in labelling_takes(args.shared, args.segments_per_subject, seed))
        for seed, t in takes:
            subjects.add(t.subject)
            for mode in modes:
                got = run_take(t.take, t.marker_set, t.skeleton, t.model, mode,
                               args.truth_noise_m)
                rows.setdefault((t.set_name, t.condition, mode), []).extend(got)
                by_seed.setdefault((t.set_name, t.condition, mode, seed), []).extend(got)
                s = summarise(got)
                print(f"{t.subject} segment {t.segment} seeds +{seed} {t.set_name} "
                      f"{t.condition} {mode}: "
                      f"right {100 * s['labels_right']:.2f} %, present "
                      f"{100 * s['present']:.1f} %, merged {100 * s['merged_share']:.1f} %, "
                      f"rms {s['rms_mm']:.2f} mm, lost runs {s['lost_runs']}", flush=True)
    results = [{"markers": key[0], "condition": key[1], "mode": key[2],
                "depth_noise_mm": 1e3 * depth_noise_m(CONDITIONS[key[1]]), **summarise(r)}
               for key, r in rows.items()]
    per_seed = [{"markers": key[0], "condition": key[1], "mode": key[2], "seeds": key[3],
                 **{k: v for k, v in summarise(r).items() if k in ("labels_right", "present",
                                                                    "rms_mm", "median_mm")}}
                for key, r in by_seed.items()]
    print(f"\n{'markers':8} {'condition':9} {'mode':12} {'right':>8} {'present':>8} "
          f"{'all':>6} {'merged':>7} {'rms':>6} {'median':>7} {'lost':>5} {'cpu ms':>7} "
          f"{'body mm':>15}")
    for r in results:
        print(f"{r['markers']:8} {r['condition']:9} {r['mode']:12} "
              f"{100 * r['labels_right']:7.2f}% {100 * r['present']:7.1f}% "
              f"{100 * r['present_all']:5.1f}% {100 * r['merged_share']:6.1f}% "
              f"{r['rms_mm']:6.2f} {r['median_mm']:7.2f} {r['lost_runs']:5d} "
              f"{r['cpu_ms_per_pair']:4.2f}/{r['cpu_ms_per_pair_p99']:.1f} "
              f"{r['body_labelled_median_mm']:5.0f}/{r['body_labelled_p90_mm']:.0f} "
              f"{r['body_unlabelled_median_mm']:5.0f}/{r['body_unlabelled_p90_mm']:.0f}")
    print("\nwhy (% of the labels given, then of the clear marker-frames; `label_causes`):")
    print(f"{'markers':8} {'condition':9} {'mode':12} " + " ".join(f"{c:>15}" for c in CAUSES))
    for r in results:
        print(f"{r['markers']:8} {r['condition']:9} {r['mode']:12} "
              + " ".join(f"{100 * r[c]:14.2f}%" for c in CAUSES))
    if len(seeds) > 1:
        print("per seed offset (labels right / present):")
        for r in per_seed:
            print(f"  {r['markers']:8} {r['condition']:9} {r['mode']:12} +{r['seeds']:<5} "
                  f"{100 * r['labels_right']:7.2f}% {100 * r['present']:6.1f}%")
    load = (load_before, os.getloadavg()[0])
    print(f"targets: {TARGETS} ({time.perf_counter() - started:.0f} s, load average "
          f"{load[0]:.1f} -> {load[1]:.1f})")
    write_report(args.out, {"subjects": sorted(subjects), "targets": TARGETS,
                            "truth_noise_m": args.truth_noise_m, "seeds": seeds,
                            "rigs": {k: vars(v) for k, v in CONDITIONS.items()},
                            "load_average": load, "seconds": time.perf_counter() - started,
                            "results": results, "results_per_seed": per_seed})


if __name__ == "__main__":
    main()
