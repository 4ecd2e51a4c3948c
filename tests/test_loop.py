"""The live loop's threading contract (`runtime.live.loop`): nothing dropped with --pace none, the
oldest frames dropped and counted behind a real-time source, a failing sink isolated, a clean
stop, bounded statistics; and `pantomap live` stopped by SIGTERM keeps its recording."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from runtime.formats.bvh import read_bvh
from runtime.formats.track import write_track
from runtime.types.frames import MarkerFrame
from runtime.live.loop import LatencyHistogram, LiveLoop, LogHistogram
from runtime.types.pose_frame import PoseFrame
from solver.conventions import NS_PER_S
from solver.kinematics import forward_kinematics
from runtime.formats.bvh import load_bvh_motion

from conftest import REPO_ROOT

LABELS = ("a",)


def frames(count, period_ns=NS_PER_S // 30, sleep_s=0.0):
    for i in range(count):
        if sleep_s:
            time.sleep(sleep_s)
        yield MarkerFrame(i * period_ns, i, LABELS, np.full((1, 3), float(i)))


def to_pose(frame, result):
    return [PoseFrame(frame.index, frame.timestamp_ns, np.eye(3)[None], np.zeros((1, 3)),
                      frame.positions_world_m, frame.positions_world_m)]


class Collect:
    def __init__(self, name="collect", delay_s=0.0, fail_at=None):
        self.name, self.delay_s, self.fail_at = name, delay_s, fail_at
        self.indices = []

    def send(self, frame):
        if self.fail_at is not None and frame.index == self.fail_at:
            raise RuntimeError("boom")
        time.sleep(self.delay_s)
        self.indices.append(frame.index)


def test_idle_work_runs_between_frames_on_the_solver_thread():
    """With a source slower than the solver, the loop does the solver's idle work while it
    waits, on the solver's own thread, between one frame's solve and the next."""
    calls = []

    def solve(frame):
        calls.append(("solve", threading.get_ident()))

    def prepare():
        calls.append(("prepare", threading.get_ident()))

    stats = LiveLoop(frames(20, sleep_s=0.02), solve, to_pose, drop_late=True,
                     prepare=prepare).run()
    assert stats.frames_out == 20
    kinds = [kind for kind, _ in calls]
    assert kinds[0] == "solve" and kinds.count("solve") == 20
    assert kinds.count("prepare") >= 1
    assert len({ident for _, ident in calls}) == 1
    assert all(a != "prepare" or b == "solve" for a, b in zip(kinds, kinds[1:]))


def test_pace_none_drops_nothing():
    sink = Collect()
    stats = LiveLoop(frames(200), lambda f: None, to_pose, [sink]).run()
    assert stats.frames_in == stats.frames_out == 200
    assert stats.dropped == stats.dropped_late == 0
    assert sink.indices == list(range(200))
    assert stats.stages["solve"].count == 200


def test_a_slow_solver_behind_a_realtime_source_drops_the_oldest():
    def slow(_frame):
        time.sleep(0.01)
    started = time.monotonic()
    stats = LiveLoop(frames(300, sleep_s=0.001), slow, to_pose, [], drop_late=True).run()
    assert stats.frames_in == 300
    assert stats.dropped_late > 0
    assert stats.frames_out + stats.dropped_late == 300
    assert time.monotonic() - started < 300 * 0.01        # the source never waited


def test_duplicate_and_out_of_order_timestamps_are_dropped():
    def source():
        for t in (0, 1, 1, 3, 2, 4):
            yield MarkerFrame(t, t, LABELS, np.zeros((1, 3)))
    stats = LiveLoop(source(), lambda f: None, to_pose).run()
    assert stats.dropped == 2 and stats.frames_out == 4


def test_a_failing_sink_does_not_stop_the_loop_or_the_others(capsys):
    good, bad = Collect("good"), Collect("bad", fail_at=5)
    stats = LiveLoop(frames(50), lambda f: None, to_pose, [bad, good]).run()
    assert good.indices == list(range(50))
    assert bad.indices == list(range(5))
    assert "RuntimeError: boom" in stats.sink_errors["bad"]
    assert "sink bad failed" in capsys.readouterr().err


def test_a_slow_sink_loses_its_oldest_frames_only():
    # the slow sink takes 10 frame periods a frame; the fast one has the whole period to spare
    slow, fast = Collect("slow", delay_s=0.02), Collect("fast")
    stats = LiveLoop(frames(200, sleep_s=0.002), lambda f: None, to_pose,
                     [slow, fast], drop_late=True).run()
    assert fast.indices == list(range(200))
    assert stats.sink_dropped["slow"] > 0
    assert len(slow.indices) + stats.sink_dropped["slow"] == 200
    assert slow.indices == sorted(slow.indices) and slow.indices[-1] == 199


def test_stop_ends_an_endless_source():
    def endless():
        i = 0
        while True:
            yield MarkerFrame(i, i, LABELS, np.zeros((1, 3)))
            i += 1
    sink = Collect()
    loop = LiveLoop(endless(), lambda f: time.sleep(0.001), to_pose, [sink])
    threading.Timer(0.3, loop.stop).start()
    stats = loop.run()
    assert stats.frames_out > 10
    assert len(sink.indices) == stats.frames_out


def test_latency_histogram_percentiles():
    rng = np.random.default_rng(1)
    values = (rng.lognormal(np.log(2e6), 0.6, 5000)).astype(np.int64)
    h = LatencyHistogram()
    for v in values:
        h.add(int(v))
    for q in (50, 90, 99):
        np.testing.assert_allclose(h.percentile_ms(q), np.percentile(values, q) / 1e6,
                                   rtol=0.03)
    assert h.percentile_ms(100) == values.max() / 1e6
    assert np.isnan(LatencyHistogram().percentile_ms(50))


def test_a_log_histogram_fills_the_same_bins_one_value_or_many_at_a_time():
    rng = np.random.default_rng(2)
    values = np.concatenate([rng.lognormal(np.log(0.01), 1.0, 3000), [0.0, 1e-7, 1e3]])
    one, many = LogHistogram(1e-5, 6), LogHistogram(1e-5, 6)
    for v in values:
        one.add(v)
    many.add_many(values)
    np.testing.assert_array_equal(one.counts, many.counts)
    assert one.count == many.count == len(values) and one.max == many.max == 1e3
    np.testing.assert_allclose(many.percentile(50), np.percentile(values, 50), rtol=0.03)


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_sigterm_stops_live_cleanly_and_keeps_the_recording(tmp_path):
    take = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
    truth, _, _ = load_bvh_motion(take)
    names = ["Hips", "Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"]
    _, pos = forward_kinematics(truth.skeleton.parents, truth.rot_local, truth.pos_local_m)
    markers = pos[:, [truth.skeleton.index(n) for n in names]]
    track = tmp_path / "take.npz"
    stamps = (np.arange(len(markers)) * NS_PER_S // 30).astype(np.int64)
    write_track(track, names, stamps, markers, 30.0)
    out, stats = tmp_path / "out.bvh", tmp_path / "stats.json"
    cmd = [sys.executable, "-m", "runtime.cli", "live",
           "--model", str(REPO_ROOT / "runtime" / "data" / "default_model.npz"),
           "--skeleton", str(take),
           "--markers", str(REPO_ROOT / "recordings" / "markersets" / "six_joint_centres.toml"),
           "--source", f"replay:{track}", "--loop", "1000", "--record", str(out),
           "--stats", str(stats), "--quiet"]
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, env={**os.environ, "PYTHONPATH": str(REPO_ROOT)})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (out.exists() and out.stat().st_size > 20000):
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 0
    report = json.loads(stats.read_text())
    written = read_bvh(out)
    assert written.num_frames == report["frames_out"] > 0


def test_lockstep_reads_a_frame_once_the_one_before_is_solved():
    """``lockstep`` (a camera source labelling by the solver's predictions, --pace none): the
    source reads frame k only after frames 0..k-1 are solved or dropped; without it, it
    reads ahead."""
    for lockstep in (True, False):
        solved, seen_at_read = [], []

        def source():
            for i, frame in enumerate(frames(30)):
                seen_at_read.append(len(solved))
                yield frame if i != 10 else MarkerFrame(0, 10, LABELS, np.zeros((1, 3)))

        def solve(frame):
            time.sleep(0.002)
            solved.append(frame.index)

        stats = LiveLoop(source(), solve, to_pose, lockstep=lockstep).run()
        assert stats.dropped == 1                   # frame 10's stamp is out of order
        if lockstep:
            assert seen_at_read == [k - (k > 10) for k in range(30)]
        else:
            assert any(s < k - 1 for k, s in enumerate(seen_at_read))
