"""Accuracy on real markers without a skeleton ground truth (issue 18): leave one marker out.

    .venv/bin/python -m bench.markers.bench_c3d_holdout [--max-frames 300] [--every 1]
        [--offsets nominal,rest,motion] [--out bench/results/c3d_holdout.json]

The real CMU Vicon takes in ``../shared/mocap/c3d`` (41 markers, 120 Hz, taken every 4th frame
for the model's 30 fps, at most ``--max-frames`` of them) go through the live solver at its
defaults, with the default model, the bundled skeleton (`bench.live.bench_live.BUNDLED_SKELETON`)
and `recordings/markersets/cmu41.toml`, with the marker offsets of each ``--offsets`` case:

nominal
    the marker set's offsets as they are;
rest
    `pantomap calibrate markers` as it was before issue 18: fitted on the take's first second
    as a rest pose (`solver.marker_calibration.calibrate_marker_offsets`);
motion
    fitted jointly with the poses over the whole take, started from the live solve's poses,
    ``--rounds`` times (`runtime.cameras.calibrate_markers.fit_offsets_over_motion`, as ``pantomap
    calibrate markers``).

Calibrations use every marker of the take, on all its frames, or with ``--split`` on its
first half, the held-out figures then taken on the second half (frames whose markers no
calibration saw; the rest case fits the take's first second either way). Then, for every
marker (every ``--every``-th), the take is solved once more with that marker hidden for its
whole length, and the hidden marker's solved position (its joint's pose and its calibrated
offset) is compared with its recording on every frame it was recorded: the **held-out
error**, what the other markers and the prior say of a place on the body no marker told the
solver about. Beside it the
**fitted residual**: the distance between the solved and recorded markers of the full solve,
which only says how closely the solver followed what it was given. **Jitter**: the solved
markers' mean acceleration over the recorded ones' (full solve, frames where recorded).

Writes per-marker rows and per-file, per-case summaries (medians over markers of each
marker's median over frames).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from threadpoolctl import threadpool_limits

from bench.live.bench_live import BUNDLED_SKELETON, DEFAULT_MODEL, c3d_markers
from bench.common import bench_arguments, write_report
from bench.live.live_markers import MARKER_SETS, marker_tracks
from bench.live.live_solves import solve_live
from runtime.types.marker_set import load_marker_set
from runtime.skeleton_file import load_skeleton
from runtime.cameras.calibrate_markers import MOTION_ROUNDS, fit_offsets_over_motion
from solver.marker_calibration import calibrate_marker_offsets
from solver.motion_calibration import ROTATION_SIGMA_RAD
from solver.model_file import load_model

CASES = ("nominal", "rest", "motion")
REST_SECONDS = 1.0


def calibrated(case: str, model, marker_set, skeleton, markers: np.ndarray, fps: float,
               rounds: int = MOTION_ROUNDS, rotation_sigma_rad: float = ROTATION_SIGMA_RAD):
    """The marker set with the offsets of ``case`` (module docstring; ``motion`` starts
    from the live solve with the marker set's offsets)."""
    if case == "nominal":
        return marker_set
    if case == "rest":
        head = markers[:max(1, int(round(REST_SECONDS * fps)))]
        fit = calibrate_marker_offsets(skeleton, marker_set.joints, marker_set.offsets_m, head)
        return replace(marker_set, offsets_m=fit.offsets_m)
    return fit_offsets_over_motion(marker_set, skeleton, model, markers, rounds,
                                   rotation_sigma_rad=rotation_sigma_rad)[0]


def acceleration(track: np.ndarray) -> np.ndarray:
    """(T - 2, M) norms of the second differences, NaN where a frame is missing."""
    return np.linalg.norm(track[2:] - 2 * track[1:-1] + track[:-2], axis=-1)


def evaluate(model, skeleton, marker_set, markers: np.ndarray, fps: float, every: int
             ) -> tuple[list[dict], dict]:
    """Per-marker held-out rows and the full solve's figures for one take and offset case."""
    motion, _, _ = solve_live(model, skeleton, marker_set, markers, fps)
    solved = marker_tracks(motion, marker_set)
    seen = ~np.isnan(markers[..., 0])
    residual = np.linalg.norm(solved - markers, axis=-1)
    acc_rec, acc_sol = acceleration(markers), acceleration(solved)
    both = np.isfinite(acc_rec)
    full = {"residual_cm_p50": float(100 * np.median(residual[seen])),
            "jitter": float(acc_sol[both].mean() / acc_rec[both].mean())}
    rows = []
    for i in range(0, len(marker_set.names), every):
        if not seen[:, i].any():
            continue
        hidden = markers.copy()
        hidden[:, i] = np.nan
        motion_i, _, _ = solve_live(model, skeleton, marker_set, hidden, fps)
        error = np.linalg.norm(marker_tracks(motion_i, marker_set)[:, i] - markers[:, i],
                               axis=-1)[seen[:, i]]
        rows.append({"marker": marker_set.names[i], "held_out_cm": float(100 * np.median(error)),
                     "fitted_cm": float(100 * np.median(residual[seen[:, i], i]))})
    return rows, full


def main() -> None:
    def extra(parser):
        parser.add_argument("--max-frames", type=int, default=300)
        parser.add_argument("--every", type=int, default=1, help="hold out every k-th marker")
        parser.add_argument("--rounds", type=int, default=MOTION_ROUNDS,
                            help="motion: rounds of live solve and fit")
        parser.add_argument("--rotation-sigma", type=float, default=ROTATION_SIGMA_RAD,
                            help="motion: each joint's turn about the live solve's, rad")
        parser.add_argument("--split", action="store_true",
                            help="calibrate on each take's first half, hold markers out on its "
                                 "second half")
        parser.add_argument("--files", default="", help="comma-separated C3D names (default all)")
        parser.add_argument("--offsets", default=",".join(CASES),
                            help=f"comma-separated subset of {','.join(CASES)}")

    args = bench_arguments(__doc__, "c3d_holdout", extra)
    cases = [c for c in args.offsets.split(",") if c]
    if set(cases) - set(CASES):
        raise SystemExit(f"--offsets: unknown {', '.join(sorted(set(cases) - set(CASES)))}")
    started = time.perf_counter()
    model = load_model(DEFAULT_MODEL)
    skeleton = load_skeleton(BUNDLED_SKELETON)[0]
    nominal = load_marker_set(MARKER_SETS["dense"], skeleton)
    rows, summary = [], []
    with threadpool_limits(limits=1):
        for path in sorted((args.shared / "c3d").glob("*.c3d")):
            if args.files and path.name not in args.files.split(","):
                continue
            markers, fps, info = c3d_markers(path, nominal, model.fps, args.max_frames)
            for case in cases:
                t0 = time.perf_counter()
                half = len(markers) // 2 if args.split else 0
                marker_set = calibrated(case, model, nominal, skeleton,
                                        markers[:half] if half else markers, fps,
                                        args.rounds, args.rotation_sigma)
                calib_s = time.perf_counter() - t0
                shift = np.linalg.norm(marker_set.offsets_m - nominal.offsets_m, axis=1)
                per_marker, full = evaluate(model, skeleton, marker_set, markers[half:], fps,
                                            args.every)
                rows += [{"file": path.name, "offsets": case, **r} for r in per_marker]
                summary.append({
                    "file": path.name, "offsets": case, "frames": len(markers) - half,
                    "calibration_frames": half or len(markers),
                    "held_out_cm_p50": float(np.median([r["held_out_cm"] for r in per_marker])),
                    "fitted_cm_p50": float(np.median([r["fitted_cm"] for r in per_marker])),
                    **full, "offset_shift_cm_mean": float(100 * shift.mean()),
                    "calibration_s": calib_s})
                s = summary[-1]
                print(f"{path.name} {case}: held out {s['held_out_cm_p50']:.2f} cm, fitted "
                      f"{s['fitted_cm_p50']:.2f} cm (full solve {s['residual_cm_p50']:.2f}), "
                      f"jitter {s['jitter']:.2f}, offsets moved {s['offset_shift_cm_mean']:.1f} "
                      f"cm, calibration {calib_s:.1f} s", flush=True)
    write_report(args.out, {"seconds": time.perf_counter() - started, "every": args.every,
                            "rounds": args.rounds, "rotation_sigma_rad": args.rotation_sigma,
                            "split": args.split,
                            "max_frames": args.max_frames, "summary": summary, "rows": rows})


if __name__ == "__main__":
    main()
