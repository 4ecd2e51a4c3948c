"""Plot MAP's key-frame error against how hard its dynamics are pulled towards a random walk.

Reads `bench.offline.bench_keyframes` results of models trained with
``--ridge-target random-walk`` at several ``--ridge`` strengths (and, at strength 0, the plain
least-squares run), and draws the mean angle and joint-position error of ``map`` per key count
against the strength, with ``interp`` as a line: a random walk's in-betweens are linear
interpolation, so a strong enough pull makes MAP interpolate.

    .venv/bin/python -m bench.offline.plot_keyframes_shrinkage \\
        bench/results/keyframes_full_k1.json bench/results/keyframes_random_walk_*.json \\
        --out bench/results/keyframes_random_walk.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

KEY_COUNTS = (6, 4, 2)


def series(paths: list[Path]) -> tuple[list[float], dict, dict]:
    """Strengths (sorted), and per (key count, metric) MAP's values and interp's value."""
    runs = []
    for p in paths:
        report = json.loads(p.read_text())
        settings = report["settings"]
        if settings["ridge"] > 0 and settings.get("ridge_target") != "random-walk":
            raise SystemExit(f"{p}: not a random-walk run (ridge_target "
                             f"{settings.get('ridge_target')!r})")
        runs.append((settings["ridge"], report["summary"]))
    runs.sort(key=lambda r: r[0])
    map_values, interp = {}, {}
    for _, summary in runs:
        for s in summary:
            if s["subject"] != "all":
                continue
            for metric in ("deg", "cm"):
                key = (s["keys"], metric)
                if s["method"] == "map":
                    map_values.setdefault(key, []).append(s[metric])
                elif s["method"] == "interp":
                    interp[key] = s[metric]
    return [r[0] for r in runs], map_values, interp


def main() -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("results", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    ridges, map_values, interp = series(args.results)
    x = [max(r, 1.0) for r in ridges]                     # 0 (plain LS) drawn at 1
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    units = ("angle, °/joint/frame", "joint position, cm")
    for ax, metric, unit in zip(axes, ("deg", "cm"), units):
        for count, colour in zip(KEY_COUNTS, ("C0", "C1", "C2")):
            ax.plot(x, map_values[(count, metric)], "o-", color=colour, label=f"map, {count} keys")
            ax.axhline(interp[(count, metric)], color=colour, ls="--", lw=1,
                       label=f"interp, {count} keys")
        ax.set_xscale("log")
        ax.set_xlabel("pull towards a random walk (ridge, frames; 0 drawn at 1)")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Key frames, leave-subject-out: MAP approaches interpolation from above")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
