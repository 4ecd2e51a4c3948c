"""Markers worn off the marker set's offsets, calibrated from a walk (issue 18's target: within
10 % of the figures with the true offsets).

    .venv/bin/python -m bench.markers.bench_worn_offsets [--seed 0] [--out ...]

`bench.live.bench_live`'s held-out walks and folds, the 41 CMU markers (clean), worn at offsets
`SHIFT_M` (2-4 cm) off the marker set's in a random direction per marker (so left and right
differ), seeded per clip. Each walk is solved live (defaults) with:

true
    the offsets the markers were worn at;
nominal
    the marker set's;
calibrated
    fitted over the walk itself, with no rest pose, as ``pantomap calibrate markers`` does
    (`runtime.cameras.calibrate_markers.fit_offsets_over_motion`; ``--rounds`` and
    ``--rotation-sigma`` override its defaults; ``--pose-prior`` adds the model's pose
    density to the fit).

With ``--bones`` the solver is not given the performer's skeleton but the bundled one
(`bench.live.bench_live.BUNDLED_SKELETON`, CMU subject 5's: a generic skeleton; for subject 5
itself it is their own), and a fourth case fits the bone lengths too (``calibrate markers
--bones``): ``bones``, solved on the fitted skeleton. ``bone_cm`` is the mean distance of the
fitted joints' offsets from the performer's.

Reported: joint position and angle error against the truth, frame-weighted over the walks.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import replace

import numpy as np
from threadpoolctl import threadpool_limits

from bench.live.bench_live import (BUNDLED_SKELETON, held_out_clips, leave_subject_out,
                              walking_subjects)
from bench.common import bench_arguments, write_report
from bench.live.live_markers import MARKER_SETS, marker_tracks
from bench.live.live_scores import observable_joints, score
from bench.live.live_solves import FPS, solve_live
from runtime.cameras.calibrate_markers import MOTION_ROUNDS, fit_offsets_over_motion
from runtime.types.marker_set import load_marker_set
from runtime.skeleton_file import load_skeleton
from runtime.offline.training import load_clips
from solver.motion_calibration import ROTATION_SIGMA_RAD
from solver.synthesis import output_layout

SHIFT_M = (0.02, 0.04)
CASES = ("true", "nominal", "calibrated")
BONE_CASES = CASES + ("bones",)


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
        parser.add_argument("--pose-prior", action="store_true")
        parser.add_argument("--bones", action="store_true",
                            help="solve on a generic skeleton and fit the bones too")
        parser.add_argument("--subjects", type=int, default=None,
                            help="only the first N held-out subjects (a quick look)")

    args = bench_arguments(__doc__, "worn_offsets", extra)
    started = time.perf_counter()
    clips = load_clips([args.shared / "body" / "cmu31"], FPS, quiet=True)
    generic = load_skeleton(BUNDLED_SKELETON)[0] if args.bones else None
    cases = BONE_CASES if args.bones else CASES
    rows = []
    with threadpool_limits(limits=1):
        for subject, model in leave_subject_out(clips, walking_subjects(clips)[:args.subjects]):
            for name, truth in held_out_clips(clips, subject, "walk", 300):
                nominal = load_marker_set(MARKER_SETS["dense"], truth.skeleton)
                rng = np.random.default_rng([args.seed, zlib.crc32(name.encode())])
                true_set = replace(nominal, offsets_m=worn(nominal, rng))
                markers = marker_tracks(truth, true_set)
                layout = output_layout(model, truth.skeleton)
                given = truth.skeleton if generic is None else generic
                skeletons = dict.fromkeys(cases, given) | {"true": truth.skeleton}
                sets = {"true": true_set, "nominal": nominal}
                for case, bones in (("calibrated", False), ("bones", True))[:len(cases) - 2]:
                    sets[case], fit = fit_offsets_over_motion(
                        nominal, given, model, markers, args.rounds,
                        rotation_sigma_rad=args.rotation_sigma, pose_prior=args.pose_prior,
                        bones=bones)
                    skeletons[case] = fit.skeleton(given)
                for case in cases:
                    motion, _, _ = solve_live(model, skeletons[case], sets[case], markers)
                    r = score(motion, truth, sets[case], markers, markers, np.zeros(0, int),
                              np.flatnonzero(layout.modelled),
                              observable_joints(layout, sets[case]))
                    bone_cm = 100 * float(np.linalg.norm(
                        skeletons[case].offsets_m[1:] - truth.skeleton.offsets_m[1:],
                        axis=1).mean())
                    rows.append({"subject": subject, "clip": name, "offsets": case,
                                 "frames": r["frames"], "cm": r["cm"], "deg": r["deg"],
                                 "jitter": r["jitter"], "bone_cm": bone_cm})
                    print(f"{subject} {name} {case}: {r['cm']:.2f} cm {r['deg']:.1f} deg, "
                          f"bones {bone_cm:.2f} cm off", flush=True)
    summary = []
    for case in cases:
        sel = [r for r in rows if r["offsets"] == case]
        w = np.array([r["frames"] for r in sel], dtype=float)
        summary.append({"offsets": case, **{k: float(np.average([r[k] for r in sel], weights=w))
                                            for k in ("cm", "deg", "jitter", "bone_cm")}})
        print(" ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                       for k, v in summary[-1].items()))
    write_report(args.out, {"seconds": time.perf_counter() - started, "shift_m": SHIFT_M,
                            "rounds": args.rounds, "rotation_sigma_rad": args.rotation_sigma,
                            "pose_prior": args.pose_prior, "bones": args.bones,
                            "seed": args.seed, "summary": summary, "rows": rows})


if __name__ == "__main__":
    main()
