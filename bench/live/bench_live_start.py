"""Starting anywhere (issue 18, a robust start): the live solver started mid-motion, not from
a rest pose, on performers the model never saw.

    .venv/bin/python -m bench.live.bench_live_start [--every-s 1.0] [--span-s 2.0]
        [--markers six,dense] [--modes single,multi,oracle] [--out bench/results/live_start.json]

Leave-subject-out as `bench.live.bench_live` (the same folds, trained with the default settings on
every other subject), on the held-out subjects' clips of every behaviour. A fresh live solver
(defaults) starts every ``--every-s`` seconds of each clip and runs ``--span-s`` seconds of its
clean markers (the six joint centres, the 41 CMU markers). Per start: the mean joint error
over the first frame, and over the span's second half, when a start that was going to be
found has been. A start is **wrong** when that second-half error is above `WRONG_CM`: the body
settled on something other than the performer's pose (a flipped limb, a turned body).

Modes, each a variant of the first frame's start (`RecedingHorizon._start_candidates`):

single
    the one start before issue 18: the mean pose at the markers, facing them;
multi
    the live solver as it is (`RecedingHorizon._best_start`: the mean pose and the state
    density's components' means, the one of least objective after a few iterations; and a
    marker far off its body point for `solver.horizon.REINIT_FRAMES` frames solves the frame
    afresh, `RecedingHorizon._reinitialise`);
no-reinit
    ``multi`` without that re-initialisation (the live solver before it);
oracle
    the first frame started from the truth (not available to a solver; what the rest of the
    solver does with a right start);
headings
    the mean pose at the markers' heading turned by 0, 90, 180 and 270 degrees, the one of
    least objective.

Reported per marker set and mode: the share of wrong starts, the median and 90th percentile
of the second-half error, the first frame's solve time, the slowest later frame's, and how
many spans reset (the body lost) or were re-initialised.
"""

from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from bench.live.bench_live import leave_subject_out, walking_subjects
from bench.common import bench_arguments, write_report
from bench.live.live_markers import MARKER_SETS, marker_tracks
from bench.live.live_solves import FPS, run_horizon
from runtime.types.marker_set import load_marker_set
from runtime.offline.training import load_clips
from solver.horizon import HorizonSettings, RecedingHorizon
from solver.kinematics import forward_kinematics
from solver.objective import FRAME_HEADING, frame_variables
from solver.pose import features_from_motion

MODES = ("single", "multi", "oracle", "headings", "no-reinit")
#: ``headings``: the markers' heading turned by these (rad).
TURNS_RAD = (0.0, np.pi / 2, np.pi, 3 * np.pi / 2)

#: A start whose body is this far off (mean over joints, cm) a second in is wrong.
WRONG_CM = 10.0


def joint_errors_cm(motion, truth) -> np.ndarray:
    """(T,) mean joint position error per frame, cm."""
    pos = forward_kinematics(motion.skeleton.parents, motion.rot_local, motion.pos_local_m)[1]
    ref = forward_kinematics(truth.skeleton.parents, truth.rot_local, truth.pos_local_m)[1]
    return 100 * np.linalg.norm(pos - ref, axis=-1).mean(axis=1)


class SingleStart(RecedingHorizon):
    """The first frame from the mean pose at the markers, facing them, only."""

    def _start_candidates(self, markers_world_m):
        return [self._first_frame(markers_world_m)]


class HeadingsStart(RecedingHorizon):
    """The mean pose at the markers' heading turned by each of `TURNS_RAD`."""

    def _start_candidates(self, markers_world_m):
        first = self._first_frame(markers_world_m)
        out = []
        for turn in TURNS_RAD:
            v = first.copy()
            v[FRAME_HEADING] += turn
            out.append(v)
        return out


class NoReinit(RecedingHorizon):
    """The live solver without `RecedingHorizon._reinitialise`."""

    def _reinitialise(self, markers_world_m, far):
        pass


class OracleStart(RecedingHorizon):
    """The first frame started from the truth's (``truth_start``, set per take)."""

    truth_start: np.ndarray | None = None

    def _start_candidates(self, markers_world_m):
        return [self.truth_start]


def truth_variables(model, truth) -> np.ndarray:
    """The truth's first frame as the live solver's variables (root, heading, states)."""
    return frame_variables(model.pca, features_from_motion(model.layout, truth.frames(0, 1)))[0]


def main() -> None:
    def extra(parser):
        parser.add_argument("--every-s", type=float, default=1.0)
        parser.add_argument("--span-s", type=float, default=2.0)
        parser.add_argument("--markers", default="six,dense")
        parser.add_argument("--modes", default=",".join(MODES))

    args = bench_arguments(__doc__, "live_start", extra)
    every, span = int(round(args.every_s * FPS)), int(round(args.span_s * FPS))
    sets = [s for s in args.markers.split(",") if s]
    modes = [m for m in args.modes.split(",") if m]
    if set(modes) - set(MODES):
        raise SystemExit(f"--modes: unknown {', '.join(sorted(set(modes) - set(MODES)))}")
    classes = {"single": SingleStart, "multi": RecedingHorizon, "oracle": OracleStart,
               "headings": HeadingsStart, "no-reinit": NoReinit}
    started = time.perf_counter()
    clips = load_clips([args.shared / "body" / "cmu31"], FPS, quiet=True)
    rows = []
    with threadpool_limits(limits=1):
        for subject, model in leave_subject_out(clips, walking_subjects(clips)):
            for clip in (c for c in clips if c.subject == subject):
                for start in range(0, clip.motion.num_frames - span + 1, every):
                    truth = clip.motion.frames(start, start + span)
                    OracleStart.truth_start = truth_variables(model, truth)
                    for set_name, mode in ((s, m) for s in sets for m in modes):
                        marker_set = load_marker_set(MARKER_SETS[set_name], truth.skeleton)
                        markers = marker_tracks(truth, marker_set)
                        horizon = classes[mode](model, truth.skeleton, marker_set.joints,
                                                marker_set.offsets_m, FPS, HorizonSettings())
                        motion, step_ns, _ = run_horizon(horizon, model, truth.skeleton,
                                                         markers)
                        error = joint_errors_cm(motion, truth)
                        rows.append({"subject": subject, "clip": clip.path.stem,
                                     "behaviour": clip.path.parent.name, "start": start,
                                     "markers": set_name, "mode": mode,
                                     "first_cm": float(error[0]),
                                     "settled_cm": float(error[span // 2:].mean()),
                                     "first_ms": float(step_ns[0] / 1e6),
                                     "later_ms_max": float(np.max(step_ns[1:]) / 1e6),
                                     "resets": horizon.resets,
                                     "reinitialised": horizon.reinitialised})
                        r = rows[-1]
                        print(f"{subject} {r['clip']}@{start} {set_name} {mode}: first "
                              f"{r['first_cm']:.1f} cm, settled {r['settled_cm']:.1f} cm, "
                              f"{r['first_ms']:.0f} ms", flush=True)
    summary = []
    for set_name, mode in ((s, m) for s in sets for m in modes):
        sel = [r for r in rows if r["markers"] == set_name and r["mode"] == mode]
        settled = np.array([r["settled_cm"] for r in sel])
        summary.append({"markers": set_name, "mode": mode, "starts": len(sel),
                        "wrong_share": float(np.mean(settled > WRONG_CM)),
                        "settled_cm_p50": float(np.median(settled)),
                        "settled_cm_p90": float(np.percentile(settled, 90)),
                        "first_ms_p50": float(np.median([r["first_ms"] for r in sel])),
                        "first_ms_max": float(np.max([r["first_ms"] for r in sel])),
                        "later_ms_max_p50": float(np.median([r["later_ms_max"] for r in sel])),
                        "later_ms_max": float(np.max([r["later_ms_max"] for r in sel])),
                        "spans_reset": int(sum(r["resets"] > 0 for r in sel)),
                        "spans_reinitialised": int(sum(r["reinitialised"] > 0 for r in sel)),
                        "wrong": [f"{r['clip']}@{r['start']}" for r in sel
                                  if r["settled_cm"] > WRONG_CM]})
        s = summary[-1]
        print(f"{set_name} {mode}: {s['starts']} starts, wrong {100 * s['wrong_share']:.1f} %, "
              f"settled p50 {s['settled_cm_p50']:.2f} cm p90 {s['settled_cm_p90']:.2f} cm, "
              f"first frame {s['first_ms_p50']:.0f} ms (max {s['first_ms_max']:.0f}), "
              f"slowest later frame p50 {s['later_ms_max_p50']:.0f} ms "
              f"(max {s['later_ms_max']:.0f}), "
              f"{s['spans_reset']} spans reset, {s['spans_reinitialised']} re-initialised")
    write_report(args.out, {"seconds": time.perf_counter() - started, "wrong_cm": WRONG_CM,
                            "every_s": args.every_s, "span_s": args.span_s,
                            "summary": summary, "rows": rows})


if __name__ == "__main__":
    main()
