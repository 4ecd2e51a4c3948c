"""One take of `bench.cameras.bench_labelling`, frame by frame: what the labeller gave each
marker and where the body it follows had that marker (issue 19).

    PANTOMAP_FOLD_CACHE=/tmp/foldcache .venv/bin/python -m bench.cameras.trace_take
        hdm05_bk 1 six clean [--seeds 0] [--frames 30:80] [--shared ../shared/mocap]

One line per frame pair (``pantomap triangulate``'s loop, the solver following the labels):
per marker, ``L`` where the labeller gave it a point and ``-`` where it did not, then the
solved body's error at that marker against the truth (mm); then the solver's probability,
judged on the frame's arrival, that each marker it was given is a measurement (``p``: 0 for
one it was not given, or rejected as a swap or a ghost), the label epoch and the solver's
resets. What a summary hides shows here: a marker merged or occluded, the body's prediction
of it drifting off, and the labeller, which follows that prediction, never finding it again
(BENCHMARKS.md, issue 19, session 20). No result file: it prints.
"""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_limits

from bench.cameras.bench_labelling import labelling_takes, take_source
from bench.common import bench_arguments


def _extra(parser):
    parser.add_argument("subject", help="a held-out subject, e.g. hdm05_bk")
    parser.add_argument("segment", type=int, help="its segment (from 0)")
    parser.add_argument("markers", choices=("six", "dense"))
    parser.add_argument("condition", choices=("clean", "jitter"))
    parser.add_argument("--seeds", type=int, default=0, help="the rig's seed offset")
    parser.add_argument("--frames", default=":", help="first:last frame pair to print")
    parser.add_argument("--segments-per-subject", type=int, default=6)


def main() -> None:
    from runtime.cameras.triangulate import body_horizon, triangulated_frames

    args = bench_arguments(__doc__, "trace_take", _extra)
    first, _, last = args.frames.partition(":")
    first, last = int(first or 0), int(last) if last else None
    with threadpool_limits(limits=1):
        for t in labelling_takes(args.shared, args.segments_per_subject, args.seeds):
            if (t.subject, t.segment, t.set_name, t.condition) != (
                    args.subject, args.segment, args.markers, args.condition):
                continue
            take = t.take
            pairs, source = take_source(take, t.marker_set, t.skeleton)
            body = body_horizon(t.model, t.skeleton, t.marker_set, take.fps, "the rig")
            horizon = body[0]
            print("pair  " + " ".join(f"{n[:6]:>6}" for n in t.marker_set.names))
            for frame in triangulated_frames(source, body):
                i = frame.index
                pairs.drawn.pop(i)
                if i < first or (last is not None and i > last):
                    continue
                error_mm = 1e3 * np.linalg.norm(horizon.newest_markers_world_m()
                                                - take.markers_world_m[i], axis=1)
                seen = ~np.isnan(frame.positions_world_m[:, 0])
                prob = horizon.inlier_probability[-1]
                print(f"{i:4d}  " + " ".join(f"{'L' if s else '-'}{e:5.0f}"
                                             for s, e in zip(seen, error_mm))
                      + "  p " + " ".join(f"{p:.1f}" for p in prob)
                      + f"  epoch {frame.label_epoch} resets {horizon.resets}")
            return
    raise SystemExit(f"no take {args.subject} segment {args.segment} {args.markers} "
                     f"{args.condition} (subjects held out: those of the shared walks)")


if __name__ == "__main__":
    main()
