"""End-to-end latency of the game-engine feed (issue 5): marker frame in -> VMC datagram out.

    .venv/bin/python -m bench.output.bench_vmc_latency [--repeats 4] [--lag 0] [--out OUT.json]

The bundled six-marker recording of the held-out take is replayed in real time through the
live loop (`runtime.live.loop.LiveLoop`: source, solver and sink threads, the default
`RecedingHorizon` on the default model, one BLAS thread, the heap kept as `pantomap live`
keeps it: `runtime.live.heap`) into a `VmcSink` aimed at a real UDP
socket on 127.0.0.1 read by another process, as a game engine would. A frame's latency is the
monotonic time its datagram is received minus the time the source handed the frame to the loop
(both `time.monotonic_ns`: one clock for every process of the machine); the n-th datagram
belongs to the n-th frame (nothing is dropped at this rate; the script checks). ``--lag L``
emits frame t - L: the configured lag adds L frame periods on top, which is not counted here.
Figures over all frames, and in the steady state: without each run's first second (the first
frame's solve from the mean pose, 15 iterations, and the warm-up of a fresh process).
"""

from __future__ import annotations

import multiprocessing
import socket
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from bench.common import bench_arguments, write_report
from capture.replay import open_source
from runtime.live.heap import keep_freed_memory
from runtime.live.session import FramePoses
from runtime.live.loop import LiveLoop
from runtime.types.marker_set import load_marker_set
from runtime.types.pose_frame import SessionInfo
from runtime.sinks.vmc import VmcSink
from runtime.skeleton_file import load_skeleton
from solver.horizon import HorizonSettings, RecedingHorizon
from solver.model_file import load_model

REPO = Path(__file__).resolve().parents[2]
MODEL = REPO / "runtime" / "data" / "default_model.npz"
TAKE = REPO / "recordings" / "takes" / "cmu_05_01.bvh"
RECORDING = REPO / "recordings" / "takes" / "cmu_05_01_six.npz"
SIX = REPO / "recordings" / "markersets" / "six_joint_centres.toml"
FPS = 30.0


def receive(conn) -> None:
    """The receiver process: a UDP socket on 127.0.0.1 (its port sent back on ``conn``)
    that stamps each datagram's arrival (`time.monotonic_ns`, the same clock in every process
    of the machine) until ``conn`` says stop, then sends the stamps back."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    conn.send(sock.getsockname()[1])
    stamps: list[int] = []
    while not conn.poll():
        try:
            sock.recv(65536)
        except socket.timeout:
            continue
        stamps.append(time.monotonic_ns())
    sock.close()
    conn.send(stamps)


def one_run(lag: int) -> tuple[np.ndarray, int]:
    model = load_model(MODEL)
    skeleton, _, _ = load_skeleton(TAKE)
    marker_set = load_marker_set(SIX, skeleton)
    ours, theirs = multiprocessing.Pipe()
    receiver = multiprocessing.get_context("spawn").Process(target=receive, args=(theirs,),
                                                            daemon=True)
    receiver.start()
    port = ours.recv()
    handed: list[int] = []
    with open_source(f"replay:{RECORDING}", marker_set, pace="realtime") as frames:
        horizon = RecedingHorizon.for_marker_set(
            model, skeleton, marker_set, frames.fps, HorizonSettings(window=max(2, lag + 1),
                                                                     lag=lag))

        def timed():
            for frame in frames:
                handed.append(time.monotonic_ns())
                yield frame

        sink = VmcSink("127.0.0.1", port)
        sink.open(SessionInfo(horizon.layout.skeleton, tuple(marker_set.names), frames.fps, lag))
        try:
            poses = FramePoses(horizon)
            stats = LiveLoop(timed(), lambda f: horizon.step(f.positions_world_m),
                             poses.poses, [sink], drop_late=True, prepare=horizon.prepare,
                             finish=poses.finish).run()
        finally:
            sink.close()
    time.sleep(0.3)
    ours.send("stop")
    received = ours.recv()
    receiver.join()
    lost = len(handed) - len(received) + stats.dropped_late
    # Frame k's pose goes out when frame k + lag is handed (frame 0's at once); the last
    # lag frames' go out at the end of the take and are not latencies.
    trigger = np.array([0] + [k + lag for k in range(1, len(received))])
    keep = trigger < len(handed)
    return (np.asarray(received)[keep] - np.asarray(handed)[trigger[keep]]) / 1e6, lost


def main() -> None:
    def extra(p):
        p.add_argument("--repeats", type=int, default=8)
        p.add_argument("--lag", type=int, default=0)
    args = bench_arguments(__doc__, "vmc_latency", extra)
    latencies, lost = [], 0
    keep_freed_memory()                                     # as `pantomap live` does
    with threadpool_limits(limits=1):
        for _ in range(args.repeats):
            ms, missing = one_run(args.lag)
            latencies.append(ms)
            lost += missing
    def figures(ms: np.ndarray) -> dict:
        return {"frames": int(len(ms)), "p50_ms": float(np.percentile(ms, 50)),
                "p90_ms": float(np.percentile(ms, 90)), "p99_ms": float(np.percentile(ms, 99)),
                "max_ms": float(ms.max())}

    second = int(round(FPS))
    report = {"lost_or_dropped": int(lost), "lag_frames": args.lag, "runs": args.repeats,
              **figures(np.concatenate(latencies)),
              "steady": figures(np.concatenate([ms[second:] for ms in latencies]))}
    print(report)
    write_report(args.out, report)


if __name__ == "__main__":
    main()
