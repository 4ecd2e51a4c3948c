"""Gap filling on real markers (issue 18): the real C3D takes solved whole and with gaps.

    .venv/bin/python -m bench.markers.bench_c3d_gaps [--max-frames 300] [--out ...]

The real CMU Vicon takes of ``../shared/mocap/c3d`` (as `bench.markers.bench_c3d_holdout`: the live
solver's defaults, the default model, the bundled skeleton, `cmu41.toml` with its offsets
fitted over the take's motion, `runtime.cameras.calibrate_markers.fit_offsets_over_motion`) are
solved live as recorded and with issue 18's damage: `DROPOUT` of the marker-frames missing at
random and every wrist and finger marker of the left hand (`GAP_MARKERS`) missing for
`GAP_S` seconds in the middle of the take (seeded, `SEED`).

Measured, damaged against as recorded (issue 18's target: within 1.3x):
jitter
    the solved joints' mean acceleration;
foot skate
    the toes' horizontal travel per frame over the contacts read off the as-recorded solve
    (`bench.offline.bench_keyframes.foot_contacts`), in cm/frame;
and the gap's markers' held-out error: how far the damaged solve puts them from where they
were recorded, over the gap (the recording has them; the solver did not).
"""

from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from bench.markers.bench_c3d_holdout import acceleration
from bench.offline.bench_keyframes import foot_contacts
from bench.live.bench_live import BUNDLED_SKELETON, DEFAULT_MODEL, c3d_markers
from bench.common import bench_arguments, write_report
from bench.live.live_markers import MARKER_SETS, marker_tracks
from bench.live.live_scores import toe_skate
from bench.live.live_solves import solve_live
from runtime.cameras.calibrate_markers import fit_offsets_over_motion
from runtime.types.marker_set import load_marker_set
from runtime.skeleton_file import load_skeleton
from solver.kinematics import forward_kinematics
from solver.model_file import load_model

DROPOUT = 0.10
GAP_S = 2.0
GAP_MARKERS = ("LWRA", "LWRB", "LFIN")
SEED = 18


def damaged(markers: np.ndarray, names, fps: float, rng) -> tuple[np.ndarray, np.ndarray,
                                                                   np.ndarray]:
    """The markers with the dropout and the gap; the gap's frames and markers."""
    out = markers.copy()
    out[rng.random(out.shape[:2]) < DROPOUT] = np.nan
    half = int(round(GAP_S * fps / 2))
    middle = len(out) // 2
    frames = np.arange(max(middle - half, 0), min(middle + half, len(out)))
    gap = np.array([names.index(n) for n in GAP_MARKERS])
    out[np.ix_(frames, gap)] = np.nan
    return out, frames, gap


def figures(motion, contacts) -> dict:
    pos = forward_kinematics(motion.skeleton.parents, motion.rot_local, motion.pos_local_m)[1]
    skate, steps = toe_skate(pos, contacts)
    return {"jitter_m": float(acceleration(pos).mean()),
            "skate_cm": 100 * skate / max(steps, 1), "contact_steps": steps}


def main() -> None:
    def extra(parser):
        parser.add_argument("--max-frames", type=int, default=300)

    args = bench_arguments(__doc__, "c3d_gaps", extra)
    started = time.perf_counter()
    model = load_model(DEFAULT_MODEL)
    skeleton = load_skeleton(BUNDLED_SKELETON)[0]
    nominal = load_marker_set(MARKER_SETS["dense"], skeleton)
    rows = []
    with threadpool_limits(limits=1):
        for path in sorted((args.shared / "c3d").glob("*.c3d")):
            markers, fps, _ = c3d_markers(path, nominal, model.fps, args.max_frames)
            marker_set = fit_offsets_over_motion(nominal, skeleton, model, markers)[0]
            whole, _, _ = solve_live(model, skeleton, marker_set, markers, fps)
            contacts = foot_contacts(whole)
            rng = np.random.default_rng([SEED, len(markers)])
            hurt, frames, gap = damaged(markers, list(marker_set.names), fps, rng)
            motion, _, _ = solve_live(model, skeleton, marker_set, hurt, fps)
            before, after = figures(whole, contacts), figures(motion, contacts)
            held = np.linalg.norm(marker_tracks(motion, marker_set)[np.ix_(frames, gap)]
                                  - markers[np.ix_(frames, gap)], axis=-1)
            rows.append({"file": path.name, "frames": len(markers), "as_recorded": before,
                         "damaged": after,
                         "jitter_ratio": after["jitter_m"] / before["jitter_m"],
                         "skate_ratio": after["skate_cm"] / max(before["skate_cm"], 1e-9),
                         "gap_held_out_cm_p50": float(100 * np.nanmedian(held)),
                         "gap_held_out_cm_p90": float(100 * np.nanpercentile(held, 90))})
            r = rows[-1]
            print(f"{path.name}: jitter x{r['jitter_ratio']:.2f}, foot skate "
                  f"{before['skate_cm']:.2f} -> {after['skate_cm']:.2f} cm/frame "
                  f"(x{r['skate_ratio']:.2f}, {before['contact_steps']} contact steps), gap "
                  f"markers held out p50 {r['gap_held_out_cm_p50']:.2f} cm, p90 "
                  f"{r['gap_held_out_cm_p90']:.2f} cm", flush=True)
    write_report(args.out, {"seconds": time.perf_counter() - started, "dropout": DROPOUT,
                            "gap_s": GAP_S, "gap_markers": list(GAP_MARKERS), "seed": SEED,
                            "rows": rows})


if __name__ == "__main__":
    main()
