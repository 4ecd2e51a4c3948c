"""Markers worn off the marker set's offsets, calibrated from a walk (issue 18's target: within
10 % of the figures with the true offsets).

    .venv/bin/python -m bench.bench_worn_offsets [--seed 0] [--out ...]

`bench.bench_live`'s held-out walks and folds, the 41 CMU markers (clean), worn at offsets
`SHIFT_M` (2-4 cm) off the marker set's in a random direction per marker (so left and right
differ), seeded per clip. Each walk is solved live (defaults) with:

true
    the offsets the markers were worn at;
nominal
    the marker set's;
calibrated
    fitted over the walk itself, with no rest pose, as ``pantomap calibrate markers`` does
    (`runtime.calibrate_markers.fit_offsets_over_motion`; ``--rounds`` and
    ``--rotation-sigma`` override its defaults).

Reported: joint position and angle error against the truth, frame-weighted over the walks.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import replace

import numpy as np
from threadpoolctl import threadpool_limits

from bench.bench_live import held_out_clips, leave_subject_out, walking_subjects
from bench.common import bench_arguments, write_report
from bench.live_markers import MARKER_SETS, marker_tracks
from bench.live_scores import observable_joints, score
from bench.live_solves import FPS, solve_live
from runtime.calibrate_markers import MOTION_ROUNDS, fit_offsets_over_motion
from runtime.marker_set import load_marker_set
from runtime.training import load_clips
from solver.marker_calibration import ROTATION_SIGMA_RAD
from solver.synthesis import output_layout

SHIFT_M = (0.02, 0.04)
CASES = ("true", "nominal", "calibrated")


def worn(marker_set, rng) -> np.ndarray:
    """Offsets moved 2-4 cm (uniform) in a random direction, per marker."""
    direction = rng.normal(size=marker_set.offsets_m.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return marker_set.offsets_m + direction * rng.uniform(*SHIFT_M, (len(direction), 1))


def main() -> None:
    def extra(parser):
        parser.add_argument("--seed", type=int, default=0)
        parser.add_argument("--rounds", type=int, default=MOTION_ROUNDS)
        parser.add_argument("--rotation-sigma", type=float, default=ROTATION_SIGMA_RAD)

    args = bench_arguments(__doc__, "worn_offsets", extra)
    started = time.perf_counter()
    clips = load_clips([args.shared / "body" / "cmu31"], FPS, quiet=True)
    rows = []
    with threadpool_limits(limits=1):
        for subject, model in leave_subject_out(clips, walking_subjects(clips)):
            for name, truth in held_out_clips(clips, subject, "walk", 300):
                nominal = load_marker_set(MARKER_SETS["dense"], truth.skeleton)
                rng = np.random.default_rng([args.seed, zlib.crc32(name.encode())])
                true_set = replace(nominal, offsets_m=worn(nominal, rng))
                markers = marker_tracks(truth, true_set)
                layout = output_layout(model, truth.skeleton)
                sets = {"true": true_set, "nominal": nominal,
                        "calibrated": fit_offsets_over_motion(
                            nominal, truth.skeleton, model, markers, args.rounds,
                            rotation_sigma_rad=args.rotation_sigma)[0]}
                for case in CASES:
                    motion, _, _ = solve_live(model, truth.skeleton, sets[case], markers)
                    r = score(motion, truth, sets[case], markers, markers, np.zeros(0, int),
                              np.flatnonzero(layout.modelled),
                              observable_joints(layout, sets[case]))
                    rows.append({"subject": subject, "clip": name, "offsets": case,
                                 "frames": r["frames"], "cm": r["cm"], "deg": r["deg"],
                                 "jitter": r["jitter"]})
                    print(f"{subject} {name} {case}: {r['cm']:.2f} cm {r['deg']:.1f} deg",
                          flush=True)
    summary = []
    for case in CASES:
        sel = [r for r in rows if r["offsets"] == case]
        w = np.array([r["frames"] for r in sel], dtype=float)
        summary.append({"offsets": case, **{k: float(np.average([r[k] for r in sel], weights=w))
                                            for k in ("cm", "deg", "jitter")}})
        print(" ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                       for k, v in summary[-1].items()))
    write_report(args.out, {"seconds": time.perf_counter() - started, "shift_m": SHIFT_M,
                            "rounds": args.rounds, "rotation_sigma_rad": args.rotation_sigma,
                            "seed": args.seed, "summary": summary, "rows": rows})


if __name__ == "__main__":
    main()
