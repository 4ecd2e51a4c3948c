"""Is MAP's loss to interpolation a matter of cadence? Issue 3's key-frame windows, solved with
models trained on the same data played slower or faster.

A linear dynamic model learns its training subjects' rhythms (the gait's frequencies); a
held-out walker who steps faster or slower would then get in-betweens out of phase. Each
fold's training clips are resampled in time (``--slowdowns 0.8,1,1.25``: 1.25 plays every
motion 25 % slower, so the model's gait is slower) and a model is trained on each; MAP solves
`bench.offline.bench_keyframes`' leave-subject-out windows with each. The summary gives every
slow-down's mean and the oracle: for each window and key count the slow-down whose solve has
the least angle error (a bound that picking the cadence from the keys could reach at best), and
the slow-down the solver's own objective picks (the lowest final MAP objective).

    .venv/bin/python -m bench.offline.bench_keyframes_cadence [--slowdowns 0.8,0.9,1,1.12,1.25]
        [--control-energy 1 --components 1 --ridge 0] [--out bench/results/keyframes_cadence.json]

Training settings as `bench.offline.bench_keyframes` (`bench.common.add_training_arguments`);
one BLAS thread. Writes the JSON (rows and summary) and prints the summary.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from threadpoolctl import threadpool_limits

from bench.offline.bench_keyframes import FPS, KEY_COUNTS, MIN_CLIP, held_out_windows, window_rows
from bench.common import (add_training_arguments, bench_arguments, print_summary, summarise,
                          training_settings, write_report)
from runtime.offline.training import load_clips, train_from_clips


def slowed_clips(shared, slowdown: float) -> list:
    """The cmu31 clips sampled at ``FPS * slowdown`` and labelled ``FPS``: every motion
    played ``slowdown`` times slower."""
    return [replace(c, motion=replace(c.motion, fps=FPS))
            for c in load_clips([shared / "body" / "cmu31"], FPS * slowdown, quiet=True)]


def picked(rows: list[dict], choose) -> list[dict]:
    """One row per (subject, window, keys): the MAP row ``choose`` (min over a key) picks
    among the slow-downs."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if r["method"] == "map":
            groups.setdefault((r["subject"], r["window"], r["keys"]), []).append(r)
    return [choose(g) for g in groups.values()]


def main() -> None:
    def extra(p):
        p.add_argument("--slowdowns", default="0.8,0.9,1,1.12,1.25",
                       type=lambda t: [float(v) for v in t.split(",")],
                       help="time scales of the training data (comma-separated; 1: as recorded)")
        add_training_arguments(p)
    args = bench_arguments(__doc__, "keyframes_cadence", extra)
    if not args.slowdowns or min(args.slowdowns) <= 0:
        raise SystemExit("--slowdowns must be positive numbers")
    settings = training_settings(args)
    clips = load_clips([args.shared / "body" / "cmu31"], FPS, quiet=True)
    walks = [c for c in clips if "/walk/" in c.path.as_posix()]
    slowed = {s: slowed_clips(args.shared, s) for s in args.slowdowns}
    held_out = sorted({c.subject for c in walks if c.motion.num_frames >= MIN_CLIP})
    rows = []
    with threadpool_limits(limits=1):
        for subject in held_out:
            windows = held_out_windows(walks, subject)
            for k, s in enumerate(args.slowdowns):
                model = train_from_clips([c for c in slowed[s] if c.subject != subject],
                                         settings, quiet=True)
                for w, truth in enumerate(windows):
                    rows += window_rows(model, truth, {"subject": subject, "window": w,
                                                       "slowdown": s},
                                        ("map", "interp") if k == 0 else ("map",))
            print(f"held out {subject}: {len(windows)} windows", flush=True)
    oracle = [{**r, "method": "map, oracle slow-down"}
              for r in picked(rows, lambda g: min(g, key=lambda r: r["deg"]))]
    by_objective = [{**r, "method": "map, slow-down of least objective"}
                    for r in picked(rows, lambda g: min(g, key=lambda r: r["objective"]))]
    summary = summarise(rows, {"keys": list(KEY_COUNTS), "method": ["interp"]}, ("deg", "cm"))
    summary += summarise(rows, {"keys": list(KEY_COUNTS), "method": ["map"],
                                "slowdown": args.slowdowns}, ("deg", "cm"))
    summary += summarise(oracle + by_objective, {"keys": list(KEY_COUNTS), "method": [
        "map, oracle slow-down", "map, slow-down of least objective"]}, ("deg", "cm"))
    print_summary(summary)
    chosen = np.array([r["slowdown"] for r in oracle])
    print("oracle slow-downs: " + ", ".join(f"{s:g}: {np.mean(chosen == s):.0%}"
                                            for s in args.slowdowns))
    write_report(args.out, {"settings": settings.__dict__, "held_out": held_out,
                            "summary": summary, "rows": rows})


if __name__ == "__main__":
    main()
