"""Viewer benchmarks: offscreen frames per second, and what ``--viewer`` costs the live loop.

    .venv/bin/python -m bench.output.bench_viewer [--size 1280x720] [--frames 100] [--out OUT.json]
        [--cost-frames 240] [--cost-runs 3] [--cost-hz 60] [--no-cost]

Results go to bench/results/viewer.json unless ``--out`` says otherwise.

**Offscreen fps.** One frame is `Scene.render`: upload the frame's instances and markers, draw
sky, grid, the bundled take's CMU character (31 joints and its end sites) with joint spheres,
40 observed and 40 solved markers with their residual lines, a one-second root trail, read the
image back and draw the HUD (keys ``median_ms``, ``fps_median``, ...). The ``layers_`` keys time
the same frames with the constraint layers on as well: six translucent key-frame ghosts,
five full-length trajectory paths (root, hands, feet) and two contact discs. Medians over the
timed frames, after a warm-up, on whatever OpenGL the EGL context finds (Mesa llvmpipe,
software, on the benchmark machine).

**Viewer cost.** A stand-in for the live solve runs paced at ``--cost-hz`` (keys ``cost_``)
and flat out, as a replay with ``--pace none`` does (keys ``cost_unpaced_``): per frame,
forward kinematics of the CMU skeleton and a fixed dense solve (about the work of one
Gauss-Newton step, a couple of ms), then ``ViewerSink.send`` of the frame when the viewer is
on. Runs alternate without and with a live viewer process (a 1280x720 window on a private
Xvfb, started for each run with the viewer); BLAS is held to one thread. The figures are the
per-frame median and p99 of the stand-in's own work in each mode, their ratio (1.0: no cost),
and the time spent in ``send``. The real solver replaces the stand-in when the live loop
takes sinks.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from bench.common import bench_arguments, write_report
from runtime.display.clip import auto_camera, skeleton_points
from runtime.formats.bvh import load_bvh_motion
from runtime.types.pose_frame import PoseFrame, SessionInfo
from runtime.display.render import parse_size
from solver.kinematics import forward_kinematics, points_world
from viewer.context import create_context
from viewer.hud import hud_lines
from viewer.scene import FrameState, Scene

REPO = Path(__file__).resolve().parents[2]
TAKE = REPO / "recordings" / "takes" / "cmu_05_01.bvh"
NUM_MARKERS = 40
WARM_UP_FRAMES = 10
NUM_GHOSTS = 6
PATH_JOINTS = ("Hips", "LeftHand", "RightHand", "LeftFoot", "RightFoot")
#: Size of the stand-in's dense solve per frame.
STAND_IN_UNKNOWNS = 400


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


def time_frames(ctx, size, camera, states) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds (this process's, Mesa's threads included) of each timed frame."""
    wall, cpu = [], []
    with Scene(ctx, size, camera) as scene:
        for k, frame_state in enumerate(states):
            start, start_cpu = time.perf_counter(), time.process_time()
            scene.render(frame_state)
            if k >= WARM_UP_FRAMES:
                wall.append(time.perf_counter() - start)
                cpu.append(time.process_time() - start_cpu)
    return wall, cpu


def summary(times: tuple[list[float], list[float]], prefix: str = "") -> dict:
    """The wall-clock figures, and the CPU time per frame (what other load on the machine
    does not inflate)."""
    wall, cpu = times
    median = float(np.median(wall))
    return {f"{prefix}frames_timed": len(wall), f"{prefix}median_ms": 1e3 * median,
            f"{prefix}p90_ms": 1e3 * float(np.percentile(wall, 90)),
            f"{prefix}fps_median": 1.0 / median,
            f"{prefix}cpu_median_ms": 1e3 * float(np.median(cpu))}


def offscreen_fps(size: tuple[int, int], frames: int) -> dict:
    width, height = size
    motion, _, _ = load_bvh_motion(TAKE)
    points, parents = skeleton_points(motion)
    observed, solved = marker_tracks(motion, np.random.default_rng(0))
    trail = int(round(motion.fps))
    names = motion.skeleton.names
    ghosts = points[np.linspace(0, motion.num_frames - 1, NUM_GHOSTS).astype(int)]
    paths = tuple(points[:, names.index(n)] for n in PATH_JOINTS)
    contacts = points[[20, 40], [names.index("RightToeBase"), names.index("LeftToeBase")]]
    contacts[:, 1] = 0.0

    def state(i: int, layers: bool) -> FrameState:
        i %= motion.num_frames
        extra = dict(ghosts_m=ghosts, paths_m=paths, contacts_m=contacts) if layers else {}
        return FrameState(points[i], parents, observed[i], solved[i],
                          points[max(0, i - trail):i + 1, 0],
                          hud_lines(frame=i, num_frames=motion.num_frames, fps=motion.fps,
                                    solve_ms=3.2, lag_ms=40.0, dropped=0), **extra)

    ctx = create_context(headless=True)
    camera = auto_camera(points, observed, width / height)
    count = WARM_UP_FRAMES + frames
    plain = time_frames(ctx, size, camera, [state(i, False) for i in range(count)])
    layered = time_frames(ctx, size, camera, [state(i, True) for i in range(count)])
    report = {"size": [width, height], "points": int(points.shape[1]),
              "joints": motion.skeleton.num_joints, "markers": NUM_MARKERS, **summary(plain),
              "renderer": ctx.info["GL_RENDERER"], "layers_ghosts": NUM_GHOSTS,
              "layers_paths": len(paths), "layers_contacts": len(contacts),
              **summary(layered, "layers_")}
    ctx.release()
    print(f"{width}x{height}: {report['fps_median']:.1f} fps (median {report['median_ms']:.2f} "
          f"ms, p90 {report['p90_ms']:.2f} ms, CPU {report['cpu_median_ms']:.2f} ms); with "
          f"ghosts, paths and contacts {report['layers_fps_median']:.1f} fps (median "
          f"{report['layers_median_ms']:.2f} ms, CPU {report['layers_cpu_median_ms']:.2f} ms) "
          f"on {report['renderer']}")
    return report


def _stand_in(parents, rot_local, pos_local, system, rhs) -> None:
    """One frame of stand-in solver work: forward kinematics and a dense solve."""
    forward_kinematics(parents, rot_local, pos_local)
    np.linalg.solve(system, rhs)


def _cost_run(motion, frames: list[PoseFrame], hz: float, sink) -> tuple[list, list]:
    """Run the stand-in over ``frames``, paced at ``hz`` (0: flat out); returns per-frame
    work and send times (s)."""
    rng = np.random.default_rng(1)
    half = rng.normal(size=(STAND_IN_UNKNOWNS, STAND_IN_UNKNOWNS))
    system = half @ half.T + STAND_IN_UNKNOWNS * np.eye(STAND_IN_UNKNOWNS)
    rhs = rng.normal(size=STAND_IN_UNKNOWNS)
    parents = motion.skeleton.parents
    work, send = [], []
    due = time.perf_counter()
    for frame in frames:
        due += 1.0 / hz if hz > 0 else 0.0
        start = time.perf_counter()
        _stand_in(parents, frame.rot_local, frame.pos_local_m, system, rhs)
        done = time.perf_counter()
        if sink is not None:
            sink.send(frame)
        sent = time.perf_counter()
        work.append(done - start)
        send.append(sent - done)
        if hz > 0:
            time.sleep(max(0.0, due - time.perf_counter()))
    return work, send


def viewer_cost(frames: int, runs: int, hz: float, prefix: str = "cost_") -> dict:
    from viewer.live_viewer import ViewerSink
    from viewer.xvfb import virtual_display

    motion, _, _ = load_bvh_motion(TAKE)
    observed, solved = marker_tracks(motion, np.random.default_rng(0))
    rate = hz if hz > 0 else motion.fps                  # the frames' nominal rate
    poses = [PoseFrame(i, int(i * 1e9 / rate), motion.rot_local[i % motion.num_frames],
                       motion.pos_local_m[i % motion.num_frames],
                       solved[i % motion.num_frames], observed[i % motion.num_frames],
                       solve_ns=2_000_000) for i in range(frames)]
    session = SessionInfo(motion.skeleton, tuple(f"M{k}" for k in range(NUM_MARKERS)), rate)
    times = {"off": [], "on": []}
    sends, drawn = [], []
    with virtual_display():
        for run in range(runs):
            for mode in (("off", "on") if run % 2 == 0 else ("on", "off")):
                sink = None
                if mode == "on":
                    sink = ViewerSink(size=(1280, 720))
                    sink.open(session)
                    if not sink.wait_ready(60.0):
                        raise RuntimeError("the live viewer did not start under Xvfb")
                work, send = _cost_run(motion, poses, hz, sink)
                times[mode] += work
                if sink is not None:
                    sink.close()
                    sends += send
                    drawn.append(sink.stats.get("frames_drawn", 0))
    off, on = (np.asarray(times[m]) * 1e3 for m in ("off", "on"))
    report = {"frames_per_run": frames, "runs": runs, "hz": hz,
              "work_off_median_ms": float(np.median(off)),
              "work_off_p99_ms": float(np.percentile(off, 99)),
              "work_on_median_ms": float(np.median(on)),
              "work_on_p99_ms": float(np.percentile(on, 99)),
              "ratio_median": float(np.median(on) / np.median(off)),
              "ratio_p99": float(np.percentile(on, 99) / np.percentile(off, 99)),
              "send_median_us": 1e6 * float(np.median(sends)),
              "send_p99_us": 1e6 * float(np.percentile(sends, 99)),
              "send_max_us": 1e6 * float(np.max(sends)),
              "viewer_frames_drawn_per_run": drawn}
    pace = f"at {hz:g} Hz" if hz > 0 else "flat out"
    print(f"viewer cost {pace}: stand-in work median {report['work_off_median_ms']:.3f} ms "
          f"without, {report['work_on_median_ms']:.3f} ms with the viewer (ratio "
          f"{report['ratio_median']:.3f}; p99 ratio {report['ratio_p99']:.3f}); send median "
          f"{report['send_median_us']:.0f} us, p99 {report['send_p99_us']:.0f} us, max "
          f"{report['send_max_us']:.0f} us; frames drawn per run {drawn}")
    return {prefix + key: value for key, value in report.items()}


def main() -> None:
    def extra(parser):
        parser.add_argument("--size", default="1280x720")
        parser.add_argument("--frames", type=int, default=100)
        parser.add_argument("--cost-frames", type=int, default=240)
        parser.add_argument("--cost-runs", type=int, default=3)
        parser.add_argument("--cost-hz", type=float, default=60.0)
        parser.add_argument("--no-cost", action="store_true",
                            help="skip the viewer-cost runs (they need Xvfb)")
    args = bench_arguments(__doc__, "viewer", extra)
    with threadpool_limits(1):
        report = offscreen_fps(parse_size(args.size), args.frames)
        if not args.no_cost:
            report.update(viewer_cost(args.cost_frames, args.cost_runs, args.cost_hz))
            report.update(viewer_cost(args.cost_frames, args.cost_runs, 0.0, "cost_unpaced_"))
    write_report(args.out, report)


if __name__ == "__main__":
    main()
