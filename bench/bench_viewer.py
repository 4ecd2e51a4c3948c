"""Viewer benchmark: offscreen frames per second of the headless scene.

    .venv/bin/python -m bench.bench_viewer [--size 1280x720] [--frames 100] [--out OUT.json]

Results go to bench/results/viewer.json unless ``--out`` says otherwise.

One frame is `Scene.render`: upload the frame's instances and markers, draw sky, grid, the
bundled take's CMU character (31 joints and its end sites) with joint spheres, 40 observed and
40 solved markers with their residual lines, a one-second root trail, read the image back and
draw the HUD. The figure is the median over the timed frames, after a warm-up, on whatever
OpenGL the EGL context finds (Mesa llvmpipe, software, on the benchmark machine).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from bench.common import bench_arguments, write_report
from runtime.formats.bvh import load_bvh_motion
from runtime.render import auto_camera, parse_size, skeleton_points
from solver.kinematics import forward_kinematics, points_world
from viewer.context import create_context
from viewer.hud import hud_lines
from viewer.scene import FrameState, Scene

REPO = Path(__file__).resolve().parents[1]
TAKE = REPO / "recordings" / "takes" / "cmu_05_01.bvh"
NUM_MARKERS = 40
WARM_UP_FRAMES = 10


def marker_tracks(motion, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(T, 40, 3) observed and solved markers: points a few cm off random joints, the solved
    set 1 cm of noise away, 5 % of observations hidden."""
    rot_world, pos_world = forward_kinematics(motion.skeleton.parents, motion.rot_local,
                                              motion.pos_local_m)
    joints = rng.integers(0, motion.skeleton.num_joints, NUM_MARKERS)
    offsets = rng.normal(scale=0.05, size=(NUM_MARKERS, 3))
    solved = points_world(rot_world, pos_world, joints, offsets)
    observed = solved + rng.normal(scale=0.01, size=solved.shape)
    observed[rng.random(observed.shape[:2]) < 0.05] = np.nan
    return observed, solved


def main() -> None:
    def extra(parser):
        parser.add_argument("--size", default="1280x720")
        parser.add_argument("--frames", type=int, default=100)
    args = bench_arguments(__doc__, "viewer", extra)
    width, height = parse_size(args.size)
    motion, _, _ = load_bvh_motion(TAKE)
    points, parents = skeleton_points(motion)
    observed, solved = marker_tracks(motion, np.random.default_rng(0))
    trail = int(round(motion.fps))

    def state(i: int) -> FrameState:
        i %= motion.num_frames
        return FrameState(points[i], parents, observed[i], solved[i],
                          points[max(0, i - trail):i + 1, 0],
                          hud_lines(frame=i, num_frames=motion.num_frames, fps=motion.fps,
                                    solve_ms=3.2, lag_ms=40.0, dropped=0))

    ctx = create_context(headless=True)
    camera = auto_camera(points, observed, width / height)
    times = []
    with Scene(ctx, (width, height), camera) as scene:
        states = [state(i) for i in range(WARM_UP_FRAMES + args.frames)]
        for k, frame_state in enumerate(states):
            start = time.perf_counter()
            scene.render(frame_state)
            if k >= WARM_UP_FRAMES:
                times.append(time.perf_counter() - start)
    median = float(np.median(times))
    report = {"size": [width, height], "points": int(points.shape[1]),
              "joints": motion.skeleton.num_joints, "markers": NUM_MARKERS,
              "frames_timed": len(times), "median_ms": 1e3 * median,
              "p90_ms": 1e3 * float(np.percentile(times, 90)), "fps_median": 1.0 / median,
              "renderer": ctx.info["GL_RENDERER"]}
    ctx.release()
    print(f"{width}x{height}: {report['fps_median']:.1f} fps (median {report['median_ms']:.2f} "
          f"ms, p90 {report['p90_ms']:.2f} ms) on {report['renderer']}")
    write_report(args.out, report)


if __name__ == "__main__":
    main()
