"""Foundation benchmarks: training time, FK throughput and point-Jacobian cost.

    .venv/bin/python -m bench.offline.bench_foundation [--shared ../shared/mocap]
        [--out bench/results/foundation.json]

BLAS is limited to one thread (threadpoolctl) so the figures are per core. The machine is
shared and noisy: compare figures from one run as ratios, and rerun before trusting a change.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from bench.common import bench_arguments, write_report
from runtime.offline.training import load_clips, train_from_clips
from solver.kinematics import forward_kinematics
from solver.model import TrainingSettings
from solver.pose import features_from_motion, layout_from_motions, pose_point_jacobian

REPO = Path(__file__).resolve().parents[2]


def best_of(fn, repeats: int) -> float:
    """Fastest wall time of ``repeats`` calls, seconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def time_training(data: list[Path], repeats: int = 1) -> dict:
    settings = TrainingSettings()
    result = {}

    def run():
        start = time.perf_counter()
        clips = load_clips(data, settings.fps, quiet=True)
        loaded = time.perf_counter()
        model = train_from_clips(clips, settings, quiet=True)
        done = time.perf_counter()
        result.update(load_s=loaded - start, train_s=done - loaded, total_s=done - start,
                      frames=int(sum(c.motion.num_frames for c in clips)),
                      minutes=sum(c.motion.duration_s for c in clips) / 60,
                      dx=model.num_states, du=model.num_controls)
    best = best_of(run, repeats)
    result["best_total_s"] = best
    return result


def time_kinematics(motion_clips) -> dict:
    motion = max((c.motion for c in motion_clips), key=lambda m: m.num_frames)
    parents = motion.skeleton.parents
    rot, pos = motion.rot_local, motion.pos_local_m
    fk_batch = best_of(lambda: forward_kinematics(parents, rot, pos), 5)
    one_rot, one_pos = rot[0], pos[0]
    fk_single = best_of(lambda: [forward_kinematics(parents, one_rot, one_pos)
                                 for _ in range(200)], 3) / 200
    layout = layout_from_motions([motion])
    feats = features_from_motion(layout, motion)
    rng = np.random.default_rng(0)
    out = {"joints": motion.skeleton.num_joints, "batch_frames": motion.num_frames,
           "fk_batched_frames_per_s": motion.num_frames / fk_batch,
           "fk_single_frame_us": 1e6 * fk_single,
           "pose_parameters": 4 + layout.num_features}
    for points in (6, 40):
        joints = rng.integers(0, motion.skeleton.num_joints, size=points)
        offsets = rng.normal(size=(points, 3)) * 0.05
        t = best_of(lambda: [pose_point_jacobian(layout, feats.root_pos_world_m[0],
                                                 feats.heading_rad[0], feats.y[0], joints,
                                                 offsets) for _ in range(50)], 3) / 50
        tb = best_of(lambda: pose_point_jacobian(layout, feats.root_pos_world_m,
                                                 feats.heading_rad, feats.y, joints, offsets),
                     3) / motion.num_frames
        out[f"jacobian_{points}_points_single_frame_us"] = 1e6 * t
        out[f"jacobian_{points}_points_batched_us_per_frame"] = 1e6 * tb
    return out


def main() -> None:
    args = bench_arguments(__doc__, "foundation")
    report = {}
    with threadpool_limits(limits=1):
        report["blas"] = [{k: i.get(k) for k in ("internal_api", "num_threads", "version")}
                          for i in threadpool_info()]
        report["train_bundled"] = time_training([REPO / "recordings" / "mocap"])
        print("bundled:", report["train_bundled"])
        if args.shared.is_dir():
            report["train_cmu31"] = time_training([args.shared / "body" / "cmu31"])
            print("cmu31:", report["train_cmu31"])
            report["train_bandai_walk"] = time_training([args.shared / "body" / "bandai22" /
                                                         "walk"])
            print("bandai walk:", report["train_bandai_walk"])
        clips = load_clips([REPO / "recordings" / "mocap" / "walk"], 30.0, quiet=True)
        report["kinematics"] = time_kinematics(clips)
        print("kinematics:", report["kinematics"])
    write_report(args.out, report)


if __name__ == "__main__":
    main()
