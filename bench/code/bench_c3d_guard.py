"""Does `runtime.formats.c3d_guard` have to stay (issue 21: "C3D through ezc3d only. Read in a
child process, where a crash becomes a clean InputError, and cost it")?

    .venv/bin/python -m bench.code.bench_c3d_guard [--cases 300]
        [--out bench/results/c3d_guard.json]

Two measurements:

* **What ezc3d does with damaged files, unguarded.** The fuzzer's C3D mutations
  (`tests/fuzzing.py`: byte flips, truncation, zeroed runs, odd words, empty) of the fuzzer's
  seed C3D and of a real CMU take (``../shared/mocap/c3d``, when present), each read by
  ``ezc3d.c3d`` alone in a fresh child process: it returns, raises, dies of a signal (a crash
  that would take the user's process with it) or runs past a time limit. Beside it, how many
  of the same files `check_c3d_bytes` refuses, and whether any it passes still kill ezc3d.
* **What a child process costs.** Reading the real take with `read_c3d` in the process
  (guard, ezc3d, conversion), against ezc3d's read in a child process started for it (the
  ``spawn`` and ``forkserver`` methods), median of repeated reads.
"""

from __future__ import annotations

import multiprocessing
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.common import bench_arguments, write_report

REPO = Path(__file__).resolve().parents[2]
#: A child that takes longer than this on one file counts as hung.
TIMEOUT_S = 20.0
REAL_TAKE = "cmu_02_05.c3d"


def _ezc3d_read(path: str) -> None:
    import os

    import ezc3d
    try:
        c3d = ezc3d.c3d(path)
        np.asarray(c3d["data"]["points"]).sum()
    except Exception:  # noqa: BLE001 - an exception is the outcome "raised", quietly
        os._exit(1)


def _ezc3d_points(path: str, conn) -> None:
    import ezc3d
    conn.send(np.asarray(ezc3d.c3d(path)["data"]["points"]))
    conn.close()


def unguarded_outcome(ctx, path: Path) -> str:
    """ezc3d alone on one file in a fresh child: returned, raised, signal, hung."""
    child = ctx.Process(target=_ezc3d_read, args=(str(path),))
    child.start()
    child.join(TIMEOUT_S)
    if child.is_alive():
        child.kill()
        child.join()
        return "hung"
    if child.exitcode == 0:
        return "returned"
    return "raised" if child.exitcode > 0 else f"signal {-child.exitcode}"


def guard_refuses(path: Path) -> bool:
    from runtime.formats.c3d_guard import check_c3d_bytes
    from solver.errors import InputError
    try:
        check_c3d_bytes(str(path), path.read_bytes())
    except InputError:
        return True
    return False


def child_read_s(ctx, path: Path) -> float:
    start = time.perf_counter()
    parent, child_end = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_ezc3d_points, args=(str(path), child_end))
    child.start()
    parent.recv()
    child.join()
    return time.perf_counter() - start


def main() -> None:
    def extra(parser):
        parser.add_argument("--cases", type=int, default=300,
                            help="mutated files per seed")
        parser.add_argument("--repeats", type=int, default=7)

    args = bench_arguments(__doc__, "c3d_guard", extra)
    from tests.fuzzing import mutate_bytes
    from runtime.formats.c3d import read_c3d, write_c3d
    from runtime.types.markers import MarkerTrack

    work = Path(tempfile.mkdtemp(prefix="c3d_guard_"))
    seeds = {}
    rng = np.random.default_rng(0)
    synthetic = work / "seed.c3d"
    write_c3d(synthetic, MarkerTrack(("A", "B", "C"), rng.normal(size=(30, 3, 3)), 30.0,
                                     "seed"), units="mm")
    seeds["synthetic"] = synthetic
    real = args.shared / "c3d" / REAL_TAKE
    if not real.exists():
        real = next(iter(sorted((args.shared / "c3d").rglob("*.c3d"))), None)
    if real is not None:
        seeds["cmu"] = real
    spawn = multiprocessing.get_context("spawn")
    rows, summary = [], []
    for name, seed in seeds.items():
        data = seed.read_bytes()
        counts: dict[str, int] = {}
        passed_but_killed = 0
        refused = 0
        for case in range(args.cases):
            mutated, how = mutate_bytes(data, np.random.default_rng([case, len(name)]))
            path = work / f"{name}_{case}.c3d"
            path.write_bytes(mutated)
            outcome = unguarded_outcome(spawn, path)
            refuses = guard_refuses(path)
            refused += refuses
            if not refuses and (outcome.startswith("signal") or outcome == "hung"):
                passed_but_killed += 1
            counts[outcome] = counts.get(outcome, 0) + 1
            rows.append({"seed": name, "case": case, "mutation": how, "ezc3d": outcome,
                         "guard_refuses": refuses})
            path.unlink()
        summary.append({"seed": name, "cases": args.cases, "ezc3d_alone": counts,
                        "guard_refuses": refused, "guard_passes_but_ezc3d_dies": passed_but_killed})
        print(f"{name}: ezc3d alone {counts}; the guard refuses {refused}; passes but ezc3d dies "
              f"{passed_but_killed}", flush=True)
    timing = {}
    if "cmu" in seeds:
        path = seeds["cmu"]
        in_process = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            read_c3d(path)
            in_process.append(time.perf_counter() - start)
        timing["in_process_read_c3d_s"] = float(np.median(in_process))
        for method in ("spawn", "forkserver"):
            ctx = multiprocessing.get_context(method)
            child_read_s(ctx, path)                  # the forkserver's server starts here
            timing[f"child_{method}_ezc3d_s"] = float(np.median(
                [child_read_s(ctx, path) for _ in range(args.repeats)]))
        timing["file"] = path.name
        print("timing:", timing, flush=True)
    write_report(args.out, {"summary": summary, "timing": timing, "rows": rows})


if __name__ == "__main__":
    main()
