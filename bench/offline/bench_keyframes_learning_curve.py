"""Does more training data close MAP's gap to interpolation? A learning curve for issue 3.

`bench.offline.bench_keyframes`' leave-subject-out windows (4 s walks of each held-out subject, 6, 4
and 2 keys), solved by MAP with a model trained on every other subject and, for each of those,
on every other subject but that one: the mean error at each number of training subjects. If
one more subject lowers MAP's error by much less than its gap to interpolation, more data of
this kind will not close the gap soon.

    .venv/bin/python -m bench.offline.bench_keyframes_learning_curve
        [--control-energy 1 --components 1 --ridge 0]
        [--out bench/results/keyframes_learning_curve.json]

Training settings as `bench.offline.bench_keyframes` (`bench.common.add_training_arguments`);
one BLAS thread. Writes the JSON (rows and summary) and prints the summary.
"""

from __future__ import annotations


from threadpoolctl import threadpool_limits

from bench.offline.bench_keyframes import FPS, MIN_CLIP, held_out_windows, window_rows
from bench.common import (add_training_arguments, bench_arguments, print_summary, summarise,
                          training_settings, write_report)
from runtime.offline.training import load_clips, train_from_clips

METHODS = ("map", "interp")


def main() -> None:
    args = bench_arguments(__doc__, "keyframes_learning_curve", add_training_arguments)
    settings = training_settings(args)
    clips = load_clips([args.shared / "body" / "cmu31"], FPS, quiet=True)
    walks = [c for c in clips if c.path.parent.name == "walk"]
    subjects = sorted({c.subject for c in clips})
    held_out = sorted({c.subject for c in walks if c.motion.num_frames >= MIN_CLIP})
    rows = []
    with threadpool_limits(limits=1):
        for subject in held_out:
            others = [s for s in subjects if s != subject]
            training_sets = [others] + [[s for s in others if s != d] for d in others]
            windows = held_out_windows(walks, subject)
            for keep in training_sets:
                model = train_from_clips([c for c in clips if c.subject in keep], settings,
                                         quiet=True)
                for truth in windows:
                    rows += window_rows(model, truth, {
                        "subject": subject, "training_subjects": len(keep),
                        "dropped": ",".join(sorted(set(others) - set(keep))) or "-"}, METHODS)
            print(f"held out {subject}: {len(windows)} windows, {len(training_sets)} models",
                  flush=True)
    counts = sorted({r["training_subjects"] for r in rows}, reverse=True)
    summary = summarise(rows, {"training_subjects": counts, "keys": [6, 4, 2],
                               "method": list(METHODS)}, ("deg", "cm"))
    print_summary(summary)
    write_report(args.out, {"settings": settings.__dict__, "held_out": held_out,
                            "summary": summary, "rows": rows})


if __name__ == "__main__":
    main()
