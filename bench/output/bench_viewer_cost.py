"""The cost of ``pantomap live --viewer`` on the live solve (issue 6), with the real solver.

    .venv/bin/python -m bench.output.bench_viewer_cost [--runs 4] [--out OUT.json]

The bundled six-marker recording is replayed through `runtime.live.session.run_live` in real time
(the default `RecedingHorizon` on the default model, one BLAS thread), alternately with and
without the live viewer (`viewer.live_viewer.ViewerSink`, a window on a private Xvfb, drawn
by its own process), ``--runs`` times each, interleaved so that the machine's load hits both
alike. Reported: the solve time's median and p99 in each mode, pooled over runs, and their
ratios (1.0: no cost).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from bench.common import bench_arguments, write_report
from runtime.live.session import run_live
from viewer.live_viewer import ViewerSink
from viewer.xvfb import virtual_display

REPO = Path(__file__).resolve().parents[2]
MODEL = REPO / "runtime" / "data" / "default_model.npz"
TAKE = REPO / "recordings" / "takes" / "cmu_05_01.bvh"
RECORDING = REPO / "recordings" / "takes" / "cmu_05_01_six.npz"
SIX = REPO / "recordings" / "markersets" / "six_joint_centres.toml"


def one_run(with_viewer: bool, stats_path: Path) -> dict:
    sinks = [ViewerSink()] if with_viewer else []
    run_live(MODEL, TAKE, SIX, f"replay:{RECORDING}", pace="realtime", stats=stats_path,
             quiet=True, extra_sinks=sinks, loop=2)
    return json.loads(stats_path.read_text())


def main() -> None:
    def extra(p):
        p.add_argument("--runs", type=int, default=4)
        p.add_argument("--work", type=Path, default=Path("/tmp/pantomap-bench-viewer"))
    args = bench_arguments(__doc__, "viewer_cost", extra)
    args.work.mkdir(parents=True, exist_ok=True)
    p50 = {False: [], True: []}
    p99 = {False: [], True: []}
    with threadpool_limits(limits=1), virtual_display():
        for run in range(args.runs):
            for with_viewer in (False, True):
                s = one_run(with_viewer, args.work / f"stats_{run}_{with_viewer}.json")
                p50[with_viewer].append(s["solve_ms"]["p50"])
                p99[with_viewer].append(s["solve_ms"]["p99"])
                print(f"run {run} viewer={with_viewer}: solve p50 {s['solve_ms']['p50']:.2f} "
                      f"ms, p99 {s['solve_ms']['p99']:.2f} ms", flush=True)
    off50, on50 = float(np.median(p50[False])), float(np.median(p50[True]))
    off99, on99 = float(np.median(p99[False])), float(np.median(p99[True]))
    report = {"runs": args.runs, "solve_p50_ms_without": off50, "solve_p50_ms_with": on50,
              "solve_p99_ms_without": off99, "solve_p99_ms_with": on99,
              "ratio_p50": on50 / off50, "ratio_p99": on99 / off99,
              "per_run": {"p50_without": p50[False], "p50_with": p50[True],
                          "p99_without": p99[False], "p99_with": p99[True]}}
    print(f"solve p50 {off50:.2f} -> {on50:.2f} ms (x{on50 / off50:.2f}), p99 {off99:.2f} -> "
          f"{on99:.2f} ms (x{on99 / off99:.2f})")
    write_report(args.out, report)


if __name__ == "__main__":
    main()
