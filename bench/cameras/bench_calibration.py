"""Calibration benchmark: accuracy and time of `pantomap calibrate cameras` on the synthetic
two-camera rig of the tests (known lenses and poses, 640 x 480 MP4 videos).

    .venv/bin/python -m bench.cameras.bench_calibration [--views 24] [--seeds 3]
        [--out bench/results/calibration.json]

Per seed: a new set of board poses; the errors of focal lengths (relative), principal points
(px), baseline (relative), relative rotation (deg), the floor-board world frame (up axis and
camera 0's orientation in it, deg; the origin as camera 0 sees it, mm -- this includes the
errors of the lens), the RMS reprojection errors, whether the out-of-sync frame was flagged, and the
wall time of the whole command (decoding, detection, fits) without writing the videos.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from bench.common import bench_arguments, write_report
from runtime.cameras.calibrate import run_calibrate_cameras
from capture.board_rig import RIG_BOARD, write_rig_videos


def _angle_deg(rot: np.ndarray) -> float:
    return math.degrees(float(np.linalg.norm(cv2.Rodrigues(rot)[0])))


def measure(folder: Path, views: int, seed: int) -> dict:
    rig = write_rig_videos(folder, views=views, seed=seed)
    start = time.perf_counter()
    result = run_calibrate_cameras(rig.videos, folder / "calibration.toml", RIG_BOARD,
                                   floor=rig.floor, quiet=True)
    seconds = time.perf_counter() - start
    # relative pose from the world-aligned result equals the stereo fit's
    true0, true1 = rig.cameras
    true_rel = true1.world2cam @ np.linalg.inv(true0.world2cam)
    got_rel = result.cameras[1].world2cam @ np.linalg.inv(result.cameras[0].world2cam)
    row = {"seed": seed, "views": views, "seconds": seconds,
           "baseline_rel_error": float(np.linalg.norm(got_rel[:3, 3]) / np.linalg.norm(
               true_rel[:3, 3]) - 1),
           "rotation_error_deg": _angle_deg(got_rel[:3, :3] @ true_rel[:3, :3].T),
           "stereo_rms_px": result.stereo[0].rms_px,
           "bad_frame_flagged": rig.corrupt_frame in result.stereo[0].bad_frames}
    for k, (fit, true) in enumerate(zip(result.intrinsics, rig.cameras)):
        row[f"cam{k}_focal_rel_error"] = float(fit.matrix[0, 0] / true.matrix[0, 0] - 1)
        row[f"cam{k}_principal_error_px"] = float(np.linalg.norm(fit.matrix[:2, 2]
                                                                 - true.matrix[:2, 2]))
        row[f"cam{k}_rms_px"] = fit.rms_px
    cam0, true0 = result.cameras[0], rig.cameras[0]
    up, up_true = cam0.rotation_matrix[:, 1], true0.rotation_matrix[:, 1]  # world Y in cam0
    row["up_error_deg"] = math.degrees(math.acos(min(1.0, float(up @ up_true))))
    row["cam0_world_rotation_error_deg"] = _angle_deg(cam0.rotation_matrix
                                                      @ true0.rotation_matrix.T)
    row["origin_error_mm"] = 1000 * float(np.linalg.norm(cam0.translation - true0.translation))
    return row


def main() -> None:
    def extra(parser):
        parser.add_argument("--views", type=int, default=24)
        parser.add_argument("--seeds", type=int, default=3)

    args = bench_arguments(__doc__, "calibration", extra)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(7, 7 + args.seeds):
            folder = Path(tmp) / f"seed{seed}"
            folder.mkdir()
            rows.append(measure(folder, args.views, seed))
            print(" ".join(f"{k}={v:.4f}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in rows[-1].items()))
    worst = {k: max(abs(r[k]) for r in rows) for k in rows[0]
             if isinstance(rows[0][k], float)}
    write_report(args.out, {"rows": rows, "worst": worst,
                            "all_bad_frames_flagged": all(r["bad_frame_flagged"] for r in rows)})
    print("worst:", " ".join(f"{k}={v:.4f}" for k, v in worst.items()))


if __name__ == "__main__":
    main()
