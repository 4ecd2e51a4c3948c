"""Live speed and memory (issue 4): the per-frame update, sustained throughput, and RSS over a
long replay.

    .venv/bin/python -m bench.live.bench_live_speed [--frames 600] [--soak-minutes 60]
        [--out OUT.json]

* **Per-frame update**: `RecedingHorizon.prepare` then `step`, timed apart (the live loop
  prepares while it waits for the frame, so the frame's latency is the step's), one BLAS
  thread, the bundled default model on the bundled held-out take (CMU 05, 31 joints) with the
  six joint-centre markers, for each window size in ``WINDOWS`` (the default first). Median,
  p90, p99 over the frames after the first second, and over those a second or more after any
  (re)start (`step_times`).
* **Sustained**: `pantomap live --pace none` through the whole loop
  (`runtime.live.session.run_live`, source, solver and a BVH recorder each on its thread):
  frames out per wall second.
* **Memory**: the same loop over the take replayed for ``--soak-minutes`` of recording time;
  resident set size (``/proc/self/status`` VmRSS) sampled every minute of recording, and the
  peak (VmHWM).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from bench.common import bench_arguments, write_report
from runtime.formats.bvh import load_bvh_motion
from runtime.formats.track import write_track
from runtime.live.heap import keep_freed_memory
from runtime.live.session import run_live
from runtime.types.marker_set import load_marker_set
from solver.conventions import NS_PER_S
from solver.horizon import HorizonSettings, RecedingHorizon
from solver.kinematics import forward_kinematics, points_world
from solver.model_file import load_model

REPO = Path(__file__).resolve().parents[2]
MODEL = REPO / "runtime" / "data" / "default_model.npz"
TAKE = REPO / "recordings" / "takes" / "cmu_05_01.bvh"
SIX = REPO / "recordings" / "markersets" / "six_joint_centres.toml"
WINDOWS = tuple(dict.fromkeys((HorizonSettings().window, 1, 2, 3, 4, 8)))


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def peak_rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


class RssProbe:
    """A sink that notes the process's resident set size every ``every`` frames."""

    name = "rss-probe"
    status = None

    def __init__(self, every: int):
        self.every, self.count, self.samples = every, 0, {}

    def open(self, session) -> None:
        self.samples[0] = rss_mb()

    def send(self, frame) -> None:
        self.count += 1
        if self.count % self.every == 0:
            self.samples[self.count // self.every] = rss_mb()

    def close(self) -> None:
        pass


def take_markers():
    truth, _, _ = load_bvh_motion(TAKE)
    marker_set = load_marker_set(SIX, truth.skeleton)
    rot_w, pos_w = forward_kinematics(truth.skeleton.parents, truth.rot_local,
                                      truth.pos_local_m)
    return truth, marker_set, points_world(rot_w, pos_w, marker_set.joints,
                                           marker_set.offsets_m)


def _percentiles(ms: np.ndarray) -> dict:
    return {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90)),
            "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max())}


def step_times(model, truth, marker_set, markers, window: int, frames: int) -> dict:
    """Per frame: `RecedingHorizon.prepare` (what the live loop does while it waits for the
    frame) and then `step` (markers in -> pose out), timed apart; their sum is a step alone.
    The take loops as ``pantomap live --loop`` loops it: the jump back to its first frame
    loses the body and the solver starts afresh. Percentiles over the frames after the first
    second, and (``steady``) over those a second or more after any start, where a fresh start's
    iterations are done. The process's heap is set as `pantomap live` sets it
    (`runtime.live.heap`)."""
    keep_freed_memory()
    horizon = RecedingHorizon.for_marker_set(model, truth.skeleton, marker_set, truth.fps,
                                             HorizonSettings(window=window, lag=0))
    prepare_ns, step_ns, steady = [], [], []
    started, resets = 0, horizon.resets
    for t in range(frames):
        m = markers[t % len(markers)]
        start = time.perf_counter_ns()
        horizon.prepare()
        prepared = time.perf_counter_ns()
        horizon.step(m)
        prepare_ns.append(prepared - start)
        step_ns.append(time.perf_counter_ns() - prepared)
        if horizon.resets != resets:
            started, resets = t, horizon.resets
        steady.append(t - started >= truth.fps)
    skip = int(truth.fps)
    prepare_ms = np.asarray(prepare_ns[skip:], float) / 1e6
    step_ms = np.asarray(step_ns[skip:], float) / 1e6
    steady = np.asarray(steady[skip:])
    return {"window": window, "frames": len(step_ms), **_percentiles(prepare_ms + step_ms),
            "after_prepare": _percentiles(step_ms), "prepare": _percentiles(prepare_ms),
            "steady_after_prepare": _percentiles(step_ms[steady])}


def main() -> None:
    def extra(p):
        p.add_argument("--frames", type=int, default=600)
        p.add_argument("--soak-minutes", type=float, default=60.0)
        p.add_argument("--work", type=Path, default=Path("/tmp/pantomap-bench-live"))
    args = bench_arguments(__doc__, "live_speed", extra)
    model = load_model(MODEL)
    truth, marker_set, markers = take_markers()
    report = {"steps": []}
    with threadpool_limits(limits=1):
        for window in WINDOWS:
            row = step_times(model, truth, marker_set, markers, window, args.frames)
            report["steps"].append(row)
            print(f"window {window}: step median {row['median_ms']:.2f} ms, p99 "
                  f"{row['p99_ms']:.2f} ms; prepared ahead, step median "
                  f"{row['after_prepare']['median_ms']:.2f} ms, p99 "
                  f"{row['after_prepare']['p99_ms']:.2f} ms (a second after any start: "
                  f"{row['steady_after_prepare']['median_ms']:.2f} / "
                  f"{row['steady_after_prepare']['p99_ms']:.2f} ms)", flush=True)
        args.work.mkdir(parents=True, exist_ok=True)
        track = args.work / "take.npz"
        stamps = (np.arange(len(markers)) * NS_PER_S // int(truth.fps)).astype(np.int64)
        write_track(track, list(marker_set.names), stamps, markers, truth.fps)
        start = time.perf_counter()
        stats = run_live(MODEL, TAKE, SIX, f"replay:{track}", record=args.work / "out.bvh",
                         quiet=True, loop=4)
        wall = time.perf_counter() - start
        report["sustained"] = {"frames": stats["frames_out"], "seconds": wall,
                               "frames_per_s": stats["frames_out"] / wall,
                               "solve_ms": stats["solve_ms"], "latency_ms": stats["latency_ms"]}
        print(f"sustained: {stats['frames_out'] / wall:.0f} frames/s over "
              f"{stats['frames_out']} frames", flush=True)
        probe = RssProbe(int(60 * truth.fps))
        loops = max(int(round(args.soak_minutes * 60 * truth.fps / len(markers))), 1)
        start = time.perf_counter()
        soak = run_live(MODEL, TAKE, SIX, f"replay:{track}", record=args.work / "soak.bvh",
                        quiet=True, loop=loops, extra_sinks=[probe])
        rss = {"minutes_of_recording": soak["frames_out"] / truth.fps / 60,
               "wall_s": time.perf_counter() - start, "solve_ms": soak["solve_ms"],
               "rss_mb_by_minute": probe.samples, "peak_rss_mb": peak_rss_mb()}
        report["memory"] = rss
        print(f"memory: {rss}", flush=True)
    write_report(args.out, report)


if __name__ == "__main__":
    main()
