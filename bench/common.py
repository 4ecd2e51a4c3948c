"""What the benchmark scripts share: averaging result rows into a summary, and printing it."""

from __future__ import annotations

import numpy as np

#: |e| of a 3-D Gaussian error with per-axis scale sigma is within this many sigma 95 % of
#: the time (sqrt of the chi-square(3) 95 % quantile): issue 17's test of calibration.
COVERAGE_SIGMAS = 2.795


def summarise(rows: list[dict], by: dict[str, list], metrics: tuple[str, ...]) -> list[dict]:
    """Mean of each metric over the rows of every combination of the ``by`` values (a value
    ``"all"`` matches every row). Rows missing a metric (a baseline with no iterations)
    leave it out; a NaN (a window with nothing to measure it on) is left out of its mean."""
    out = []
    keys = list(by)

    def combos(i):
        if i == len(keys):
            yield {}
            return
        for value in by[keys[i]]:
            for rest in combos(i + 1):
                yield {keys[i]: value, **rest}

    for combo in combos(0):
        sel = [r for r in rows if all(v == "all" or r[k] == v for k, v in combo.items())]
        if not sel:
            continue
        present = [m for m in metrics if all(m in r for r in sel)]
        out.append({**combo, "count": len(sel),
                    **{m: _mean_of_measured([r[m] for r in sel]) for m in present}})
    return out


def _mean_of_measured(values) -> float:
    values = np.asarray(values, dtype=float)
    return float(values[~np.isnan(values)].mean()) if (~np.isnan(values)).any() else float("nan")


def print_summary(summary: list[dict]) -> None:
    for s in summary:
        print(" ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                       for k, v in s.items()))


def bench_arguments(doc: str, result_name: str, extra=None):
    """The command line every benchmark takes: ``--shared`` (the shared motion capture) and
    ``--out`` (its JSON, default ``bench/results/<result_name>.json``); ``extra(parser)``
    may add more."""
    import argparse
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(description=doc.split("\n")[0])
    parser.add_argument("--shared", type=Path, default=repo.parent / "shared" / "mocap")
    parser.add_argument("--out", type=Path, default=repo / "bench" / "results" /
                        f"{result_name}.json")
    if extra is not None:
        extra(parser)
    return parser.parse_args()


def add_training_arguments(parser) -> None:
    """Options for the training settings of the models a benchmark trains (the defaults are
    `solver.model.TrainingSettings`'s); `training_settings` reads them back."""
    from solver.model import DEFAULT_COMPONENTS, DEFAULT_CONTROL_ENERGY, RIDGE_TARGETS

    parser.add_argument("--control-energy", type=float, default=DEFAULT_CONTROL_ENERGY,
                        help="share of the innovation energy the controls keep (1: du = dx)")
    parser.add_argument("--components", type=int, default=DEFAULT_COMPONENTS,
                        help="Gaussians in each mixture prior")
    parser.add_argument("--ridge", type=float, default=None,
                        help="pull of the transition towards its target (0: plain LS; "
                             "default: chosen by cross-validation)")
    parser.add_argument("--ridge-target", choices=RIDGE_TARGETS, default=RIDGE_TARGETS[0],
                        help="what --ridge pulls towards: constant velocity or a random walk")


def add_bandai_argument(parser) -> None:
    """``--bandai-walks``: `bench.bandai_walks.train_fold` adds them to every fold."""
    parser.add_argument("--bandai-walks", action="store_true",
                        help="add the Bandai Namco walks, retargeted, to every fold's training "
                        "data (bench only: CC BY-NC, read from --shared, never bundled)")


def training_settings(args):
    """The `solver.model.TrainingSettings` of `add_training_arguments`' options."""
    from solver.model import TrainingSettings

    return TrainingSettings(control_energy=args.control_energy, num_components=args.components,
                            ridge=args.ridge, ridge_target=args.ridge_target)


def command_line() -> str:
    """How this benchmark was run, for its report: ``.venv/bin/python -m bench.NAME ARGS``."""
    import sys
    from pathlib import Path

    import __main__

    spec = getattr(__main__, "__spec__", None)
    module = spec.name if spec is not None else f"bench.{Path(sys.argv[0]).stem}"
    return " ".join([".venv/bin/python -m", module, *sys.argv[1:]])


def write_report(path, report: dict) -> None:
    """The report as JSON at ``path``, its first field the command that made it
    (`command_line`)."""
    import json

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"command": command_line(), **report}, indent=1) + "\n")
    print(f"wrote {path}")


def summarise_weighted(rows: list[dict], by: dict[str, list], metrics: tuple[str, ...],
                       weights: dict[str, str]) -> list[dict]:
    """As `summarise`, but a metric named in ``weights`` is averaged with the weights in that
    row field (a per-clip mean weighted by the clip's frame count is the mean over all frames),
    over the rows that have the metric and a positive weight. Other metrics are plain means
    over the rows that have them."""
    import itertools

    out = []
    keys = list(by)
    for values in itertools.product(*(by[k] for k in keys)):
        combo = dict(zip(keys, values))
        sel = [r for r in rows if all(v == "all" or r[k] == v for k, v in combo.items())]
        if not sel:
            continue
        entry = {**combo, "count": len(sel)}
        for m in metrics:
            have = [r for r in sel if m in r]
            field = weights.get(m)
            if field is not None:
                have = [r for r in have if r[field] > 0]
            if not have:
                continue
            w = np.ones(len(have)) if field is None else np.array([r[field] for r in have], float)
            entry[m] = float(np.average([r[m] for r in have], weights=w))
        out.append(entry)
    return out
