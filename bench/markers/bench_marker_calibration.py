"""Markers worn off the marker set's offsets, with and without `pantomap calibrate markers`:
the live solve's accuracy on held-out walks.

    .venv/bin/python -m bench.markers.bench_marker_calibration [--shared ../shared/mocap]
        [--out bench/results/marker_calibration.json]

Leave-subject-out as `bench.live.bench_live` (its held-out walks, up to 300 frames per subject, the
default training settings). Each walk is preceded by a second of standing in the rest pose and
a second blending into the walk (`capture.synthetic_rig.with_rest_pose`), as a performer
starts a take. The dense marker set (`recordings/markersets/cmu41.toml`) is worn with every
marker moved from its offset by a fixed random error (``PLACEMENT_ERRORS_M`` per axis); the
standing pose is off the rest pose by a random rotation of every joint (``STANDING_DEG`` per
axis), blended out over the second of transition. Markers carry 1 mm of noise. Each clip
draws its own errors (seeded by `SEED` and the clip's name).

The offsets are measured as ``pantomap live --calibrate-markers`` does: on the standing second
as the rest pose (``--rest-pose``, `solver.marker_calibration.calibrate_marker_offsets`), and
over the motion of the first second (standing only) and of the first two (standing, then
blending into the walk; `runtime.cameras.calibrate_markers.fit_offsets_over_motion`), with how much
the fitted poses move (`solver.marker_calibration.pose_spread_rad`, which the still-stretch
warning reads). Then the whole
take goes through the live solver (`bench.live.live_solves.solve_live`) with each: the marker set's
offsets, the measured ones, and the true worn ones (the bound). Scored
on the walk's frames: joint position error (cm) and geodesic angle error over the moving
joints (°/joint/frame); also the offsets' error (mean distance from the worn ones).

Then the real CMU C3D files (`../shared/mocap/c3d`, no ground truth, as in `bench.live.bench_live`:
the bundled skeleton and default model, up to 300 frames near 30 fps): the offsets measured
on each file's first second (the subject is not in the skeleton's rest pose there, which the
calibration's warning says), and the live solve's marker residuals over the frames after it,
with the marker set's offsets and with the measured ones.
"""

from __future__ import annotations

import time
import zlib

import numpy as np
from threadpoolctl import threadpool_limits

from bench.bandai_walks import train_fold
from bench.live.bench_live import (BUNDLED_SKELETON, DEFAULT_MODEL, c3d_markers, held_out_clips,
                              marker_residuals_cm)
from bench.offline.bench_keyframes import errors
from bench.common import bench_arguments, print_summary, summarise, write_report
from bench.live.live_markers import MARKER_SETS, marker_tracks
from bench.live.live_solves import FPS, solve_live
from capture.synthetic_rig import with_rest_pose
from runtime.cameras.calibrate_markers import calibration_summary, fit_offsets_over_motion
from runtime.types.marker_set import MarkerSet, load_marker_set
from runtime.skeleton_file import load_skeleton
from runtime.offline.training import load_clips
from solver.marker_calibration import calibrate_marker_offsets
from solver.model import TrainingSettings
from solver.model_file import load_model
from solver.rotations import matrix_from_rotvec
from solver.skeleton import Motion

PLACEMENT_ERRORS_M = (0.01, 0.02)
STANDING_DEG = (0.0, 4.0)
REST_S = TRANSITION_S = 1.0
NOISE_M = 0.001
MAX_FRAMES = 300
SEED = 11
OFFSETS = ("marker set", "rest pose", "motion 1 s", "motion 2 s", "worn")


def standing_off_rest(motion: Motion, n_rest: int, lead: int, rotvecs: np.ndarray) -> Motion:
    """The motion with every joint but the root turned by ``rotvecs`` (J, 3) over the first
    ``n_rest`` frames, the turn fading out (smoothstep) by frame ``lead``."""
    weight = np.ones(motion.num_frames)
    x = np.arange(lead - n_rest) / max(lead - n_rest, 1)
    weight[n_rest:lead] = 1 - x * x * (3 - 2 * x)
    weight[lead:] = 0.0
    turn = matrix_from_rotvec(weight[:, None, None] * rotvecs[None])       # (T, J, 3, 3)
    turn[:, 0] = np.eye(3)
    return Motion(motion.skeleton, motion.rot_local @ turn, motion.pos_local_m, motion.fps)


def clip_rows(model, truth: Motion, nominal: MarkerSet, rng, about: dict) -> list[dict]:
    skeleton = truth.skeleton
    moving = model.layout.modelled_joints
    take, lead = with_rest_pose(truth, REST_S, TRANSITION_S)
    n_rest = int(round(REST_S * FPS))
    rows = []
    for error_m in PLACEMENT_ERRORS_M:
        worn = MarkerSet(nominal.names, nominal.joints,
                         nominal.offsets_m + rng.normal(0, error_m, nominal.offsets_m.shape))
        for standing_deg in STANDING_DEG:
            turned = standing_off_rest(take, n_rest, lead, rng.normal(
                0, np.radians(standing_deg), (skeleton.num_joints, 3)))
            markers = marker_tracks(turned, worn)
            markers = markers + rng.normal(0, NOISE_M, markers.shape)
            cal = calibrate_marker_offsets(skeleton, nominal.joints, nominal.offsets_m,
                                           markers[:n_rest])
            sets = {"marker set": nominal, "worn": worn,
                    "rest pose": MarkerSet(nominal.names, nominal.joints, cal.offsets_m)}
            spread = {}
            for seconds in (1, 2):
                name = f"motion {seconds} s"
                sets[name], fitted = fit_offsets_over_motion(
                    nominal, skeleton, model, markers[:int(round(seconds * FPS))])
                spread[name] = np.degrees(fitted.pose_spread_rad)
            base = {**about, "error_cm": 100 * error_m, "standing_deg": standing_deg}
            for name in OFFSETS:
                motion, _, _ = solve_live(model, skeleton, sets[name], markers, FPS)
                rows.append({**base, "offsets": name, "frames": truth.num_frames,
                             "pose_spread_deg": spread.get(name),
                             "offset_cm": float(100 * np.linalg.norm(
                                 sets[name].offsets_m - worn.offsets_m, axis=1).mean()),
                             **errors(motion.frames(lead, take.num_frames),
                                      take.frames(lead, take.num_frames), moving)})
            print(f"{about['clip']} error {100 * error_m:.0f} cm, standing {standing_deg:g} deg: "
                  + ", ".join(f"{r['offsets']} {r['cm']:.2f} cm {r['deg']:.1f} deg "
                              f"(offsets {r['offset_cm']:.2f} cm off"
                              + (f", poses spread {r['pose_spread_deg']:.1f} deg"
                                 if r['pose_spread_deg'] is not None else "") + ")"
                              for r in rows[-len(OFFSETS):]), flush=True)
    return rows


def real_c3d_rows(folder) -> list[dict]:
    """Marker residuals on the real C3D files with the marker set's and the measured offsets
    (module docstring)."""
    model = load_model(DEFAULT_MODEL)
    skeleton = load_skeleton(BUNDLED_SKELETON)[0]
    nominal = load_marker_set(MARKER_SETS["dense"], skeleton)
    rows = []
    for path in sorted(folder.glob("*.c3d")):
        markers, fps, info = c3d_markers(path, nominal, model.fps, MAX_FRAMES)
        first = int(round(fps))
        cal = calibrate_marker_offsets(skeleton, nominal.joints, nominal.offsets_m,
                                       markers[:first])
        print(f"{path.name}: " + calibration_summary(cal, nominal.names, skeleton.names))
        measured = MarkerSet(nominal.names, nominal.joints, cal.offsets_m)
        row = {"file": path.name, "frames": len(markers), "calibration_frames": first,
               "mean_shift_cm": float(100 * cal.shift_m[cal.seen].mean())}
        for name, marker_set in (("marker set", nominal), ("measured", measured)):
            motion, _, _ = solve_live(model, skeleton, marker_set, markers, fps)
            after = marker_residuals_cm(motion.frames(first, len(markers)), marker_set,
                                        markers[first:])
            row[f"{name} residual_cm_p50"] = float(np.median(after))
            row[f"{name} residual_cm_p90"] = float(np.percentile(after, 90))
        print("  residuals after the first second, p50 / p90: " + ", ".join(
            f"{n} {row[f'{n} residual_cm_p50']:.2f} / {row[f'{n} residual_cm_p90']:.2f} cm"
            for n in ("marker set", "measured")), flush=True)
        rows.append(row)
    return rows


def main() -> None:
    args = bench_arguments(__doc__, "marker_calibration")
    started = time.perf_counter()
    clips = load_clips([args.shared / "body" / "cmu31"], FPS, quiet=True)
    held_out = sorted({c.subject for c in clips if c.path.parent.name == "walk"
                       and c.motion.num_frames >= 50})
    rows = []
    with threadpool_limits(limits=1):
        for subject in held_out:
            model = train_fold([c for c in clips if c.subject != subject], TrainingSettings())
            for name, truth in held_out_clips(clips, subject, "walk", MAX_FRAMES):
                nominal = load_marker_set(MARKER_SETS["dense"], truth.skeleton)
                rows += clip_rows(model, truth, nominal,
                                  np.random.default_rng([SEED, zlib.crc32(name.encode())]),
                                  {"subject": subject, "clip": name})
        c3d = real_c3d_rows(args.shared / "c3d")
    summary = summarise(rows, {"error_cm": [100 * e for e in PLACEMENT_ERRORS_M],
                               "standing_deg": list(STANDING_DEG), "offsets": list(OFFSETS)},
                        ("cm", "deg", "offset_cm"))
    print_summary(summary)
    write_report(args.out, {"seconds": time.perf_counter() - started,
                            "held_out": held_out, "summary": summary, "rows": rows,
                            "c3d": c3d})


if __name__ == "__main__":
    main()
