"""`pantomap live`: marker frames from a source, through the receding horizon, to a pose per
frame; records the poses as BVH and writes statistics.

For now a single-threaded loop (source -> solver -> recorder); the threaded runtime with
bounded queues and sinks is issue 5.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from capture.replay import open_source
from runtime.formats.bvh import bvh_from_motion, write_bvh
from runtime.marker_set import load_marker_set
from runtime.skeleton_file import load_skeleton
from solver.errors import InputError
from solver.files import atomic_write_text
from solver.horizon import HorizonSettings, RecedingHorizon
from solver.model_file import load_model
from solver.pose import PoseFeatures, motion_from_features


def percentiles_ms(values_ns: list[int], which: dict[str, float]) -> dict[str, float]:
    if not values_ns:
        return {name: float("nan") for name in which}
    ms = np.asarray(values_ns, dtype=float) / 1e6
    return {name: float(np.percentile(ms, q)) for name, q in which.items()}


def run_live(model_path: Path, skeleton_path: Path, markers_path: Path, source: str,
             pace: str = "none", record: Path | None = None, stats: Path | None = None,
             settings: HorizonSettings = HorizonSettings(), up: str | None = None,
             quiet: bool = False) -> dict:
    model = load_model(model_path)
    skeleton, template, unit_m = load_skeleton(skeleton_path)
    marker_set = load_marker_set(markers_path, skeleton)
    poses: list[PoseFeatures] = []
    solve_ns: list[int] = []
    latency_ns: list[int] = []
    frames_in = dropped = 0
    last_timestamp = None
    with open_source(source, marker_set, pace=pace, up=up) as frames:
        try:
            horizon = RecedingHorizon(model, skeleton, marker_set.joints, marker_set.offsets_m,
                                      frames.fps, settings)
        except ValueError as exc:
            raise InputError(skeleton_path, str(exc)) from None
        for frame in frames:
            arrived = time.perf_counter_ns()
            frames_in += 1
            if last_timestamp is not None and frame.timestamp_ns <= last_timestamp:
                dropped += 1                      # out of order or duplicated
                continue
            last_timestamp = frame.timestamp_ns
            start = time.perf_counter_ns()
            poses.append(horizon.step(frame.positions_world_m))
            done = time.perf_counter_ns()
            solve_ns.append(done - start)
            latency_ns.append(done - arrived)
        fps = frames.fps
    report = {"frames_in": frames_in, "frames_out": len(poses), "dropped": dropped,
              "solve_ms": percentiles_ms(solve_ns, {"p50": 50, "p90": 90, "p99": 99,
                                                    "max": 100}),
              "latency_ms": percentiles_ms(latency_ns, {"p50": 50, "p99": 99})}
    if record is not None and poses:
        feats = PoseFeatures(np.concatenate([p.root_pos_world_m for p in poses]),
                             np.concatenate([p.heading_rad for p in poses]),
                             np.concatenate([p.y for p in poses]))
        motion = motion_from_features(horizon.layout, feats, fps)
        write_bvh(record, bvh_from_motion(motion, template, unit_m))
    if stats is not None:
        atomic_write_text(stats, json.dumps(report, indent=1) + "\n")
    if not quiet:
        s = report["solve_ms"]
        print(f"live: {report['frames_out']} of {frames_in} frames ({dropped} dropped), solve "
              f"p50 {s['p50']:.1f} ms, p99 {s['p99']:.1f} ms")
    return report
