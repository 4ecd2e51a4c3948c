"""runtime.sinks.bvh_recorder and c3d_recorder: the recording equals ``--record``'s, survives
``kill -9`` of a process that is writing it, `repair_bvh` fixes what a crash can leave; the C3D
of the solved markers reads back."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from runtime.formats.bvh import bvh_from_motion, format_bvh, read_bvh
from runtime.formats.c3d import read_c3d
from runtime.types.pose_frame import PoseFrame, SessionInfo
from runtime.sinks.base import opened_sinks
from runtime.sinks.bvh_recorder import FLUSH_INTERVAL_S, BvhRecorder, repair_bvh
from runtime.sinks.c3d_recorder import C3dRecorder
from runtime.sinks.vmc import VmcSink
from solver.errors import InputError
from solver.skeleton import Motion

from conftest import REPO_ROOT
from sink_frames import MARKER_NAMES, TAKE, frame_at, session, take
from synthetic import random_motion

BATCH = int(30 * FLUSH_INTERVAL_S)


def expected_rows(num: int) -> np.ndarray:
    """What ``--record`` writes for the first ``num`` frames of the cycled take."""
    motion, template, unit = take()
    idx = np.arange(num) % motion.num_frames
    cycled = Motion(motion.skeleton, motion.rot_local[idx], motion.pos_local_m[idx], motion.fps)
    return bvh_from_motion(cycled, template, unit).frames


def record(path, num: int) -> BvhRecorder:
    _, template, unit = take()
    recorder = BvhRecorder(path, template, unit)
    recorder.open(session())
    for k in range(num):
        recorder.send(frame_at(k))
    return recorder


def test_recording_equals_record_and_is_readable_while_open(tmp_path):
    path = tmp_path / "take.bvh"
    recorder = record(path, 2 * BATCH + 3)
    midway = read_bvh(path)                 # the file is valid while it is being written
    assert midway.num_frames == 2 * BATCH == recorder.frames_written
    recorder.close()
    recorder.close()                        # twice is fine
    bvh = read_bvh(path)
    _, template, _ = take()
    assert bvh.names == template.names and bvh.frame_time_s == template.frame_time_s
    assert [j.channels for j in bvh.joints] == [j.channels for j in template.joints]
    np.testing.assert_array_equal(bvh.frames, expected_rows(2 * BATCH + 3))
    text = path.read_text()
    assert f"\nFrames: {33:<12d}\nFrame Time: 0.03333333333333333\n" in text
    assert recorder.status.frames_sent == 2 * BATCH + 3 and recorder.status.errors == 0


def test_other_frame_rate_sets_frame_time(tmp_path):
    path = tmp_path / "take.bvh"
    _, template, unit = take()
    recorder = BvhRecorder(path, template, unit)
    recorder.open(session(fps=60.0))
    recorder.send(frame_at(0))
    recorder.close()
    assert read_bvh(path).frame_time_s == 1 / 60.0


CHILD = textwrap.dedent("""
    import sys
    import numpy as np
    from runtime.formats.bvh import load_bvh_motion
    from runtime.types.pose_frame import PoseFrame, SessionInfo
    from runtime.sinks.bvh_recorder import BvhRecorder

    motion, template, unit = load_bvh_motion(sys.argv[1])
    recorder = BvhRecorder(sys.argv[2], template, unit)
    recorder.open(SessionInfo(motion.skeleton, (), motion.fps))
    none, k = np.zeros((0, 3)), 0
    while True:
        i = k % motion.num_frames
        recorder.send(PoseFrame(k, k, motion.rot_local[i], motion.pos_local_m[i], none, none))
        k += 1
        sys.stdout.write(f"{k}\\n")
        sys.stdout.flush()
""")


@pytest.mark.parametrize("kill_after", [47, 130])
def test_kill_9_loses_at_most_a_second(tmp_path, kill_after):
    path = tmp_path / "killed.bvh"
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT), OPENBLAS_NUM_THREADS="1")
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(TAKE), str(path)], cwd=REPO_ROOT,
                             env=env, stdout=subprocess.PIPE, text=True)
    try:
        sent = 0
        for line in child.stdout:
            sent = int(line)
            if sent >= kill_after:
                child.send_signal(signal.SIGKILL)   # while it writes: it does not wait
                break
    finally:
        child.kill()
        child.wait(timeout=10)
    rest = child.stdout.read().split()
    child.stdout.close()
    sent = int(rest[-1]) if rest else sent        # frames whose send() had returned
    assert sent >= kill_after, "the child died before it was killed"
    try:
        bvh = read_bvh(path)
    except InputError:                             # killed between a flush's two writes
        repair_bvh(path)
        bvh = read_bvh(path)
    assert BATCH <= 30                              # a flush at least every second
    assert sent - BATCH <= bvh.num_frames <= sent + 1
    np.testing.assert_array_equal(bvh.frames, expected_rows(bvh.num_frames))


def test_repair_fixes_what_a_crash_can_leave(tmp_path):
    path = tmp_path / "take.bvh"
    record(path, 20).close()
    good = path.read_text()
    head, _, frames = good.partition("Frame Time: 0.03333333333333333\n")
    head += "Frame Time: 0.03333333333333333\n"
    lines = frames.splitlines(keepends=True)
    assert len(lines) == 20
    cases = {
        # killed after a flush's lines, before its count: one line more than the count
        "extra": (head.replace("Frames: 20", "Frames: 19") + "".join(lines), 20, 0),
        # a partial last line
        "partial": (head + "".join(lines) + lines[0][:17], 20, 1),
        # fewer lines than the count
        "short": (head + "".join(lines[:12]), 12, 0),
        # a power cut's zero bytes at the end, then garbage
        "zeros": (head + "".join(lines[:15]) + "\0" * 300 + "\n" + lines[0], 15, 2),
        # a bad number in a whole line: cut there
        "nan": (head + "".join(lines[:7]) + "nan" + lines[7][lines[7].index(" "):]
                + "".join(lines[8:]), 7, 13),
    }
    for name, (text, frames_kept, dropped) in cases.items():
        path.write_text(text)
        result = repair_bvh(path)
        assert (result.frames, result.dropped_lines) == (frames_kept, dropped), name
        bvh = read_bvh(path)
        np.testing.assert_array_equal(bvh.frames, expected_rows(20)[:frames_kept])
    path.write_text(good)
    assert repair_bvh(path).frames == 20 and read_bvh(path).num_frames == 20


def test_repair_refuses_a_broken_header(tmp_path):
    path = tmp_path / "cut.bvh"
    _, template, _ = take()
    path.write_text(format_bvh(template)[:500])
    with pytest.raises(InputError, match=r"cut\.bvh: the header is incomplete"):
        repair_bvh(path)
    with pytest.raises(InputError, match=r"no such file"):
        repair_bvh(tmp_path / "none.bvh")


def test_non_finite_frame_is_written_as_the_previous(tmp_path, capsys):
    path = tmp_path / "take.bvh"
    _, template, unit = take()
    recorder = BvhRecorder(path, template, unit)
    recorder.open(session())
    for k in range(4):
        frame = frame_at(k)
        if k == 2:
            pos = frame.pos_local_m.copy()
            pos[0, 1] = np.nan
            frame = PoseFrame(k, frame.timestamp_ns, frame.rot_local, pos,
                              frame.markers_solved_m, frame.markers_observed_m)
        recorder.send(frame)
    recorder.close()
    rows = read_bvh(path).frames
    np.testing.assert_array_equal(rows[2], rows[1])
    assert recorder.status.errors == 1 and "non-finite" in capsys.readouterr().err


def test_open_errors(tmp_path):
    _, template, unit = take()
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(InputError, match=r"file/x\.bvh: cannot write the BVH recording"):
        BvhRecorder(blocker / "x.bvh", template, unit).open(session())
    other = random_motion()[0].skeleton
    with pytest.raises(InputError, match=r"not the BVH template's"):
        BvhRecorder(tmp_path / "x.bvh", template, unit).open(SessionInfo(other, (), 30.0))


def test_opened_sinks_closes_what_it_opened(tmp_path):
    _, template, unit = take()
    recorder = BvhRecorder(tmp_path / "take.bvh", template, unit)
    vmc = VmcSink("127.0.0.1", 9)
    broken = C3dRecorder(tmp_path / "missing" / "x.c3d")
    with pytest.raises(InputError, match="cannot write in"):
        with opened_sinks([recorder, vmc, broken], session()):
            pass
    assert vmc.local_address is None                # closed
    with pytest.raises(RuntimeError, match="not open"):
        recorder.send(frame_at(0))                  # closed
    assert read_bvh(tmp_path / "take.bvh").num_frames == 0


# --- C3D -----------------------------------------------------------------------------------

def test_c3d_of_the_solved_markers(tmp_path):
    path = tmp_path / "solved.c3d"
    recorder = C3dRecorder(path)
    recorder.open(session())
    frames = [frame_at(k) for k in range(12)]
    for frame in frames:
        recorder.send(frame)
    assert not path.exists()                       # written at close, in one go
    recorder.close()
    track, info = read_c3d(path)
    assert track.labels == MARKER_NAMES and track.fps == 30.0 and track.num_frames == 12
    assert info.units == "mm" and info.up_axis_file == "y"
    np.testing.assert_allclose(track.positions_world_m,
                               np.stack([f.markers_solved_m for f in frames]), atol=1e-6)


def test_c3d_without_frames_writes_nothing(tmp_path, capsys):
    path = tmp_path / "none.c3d"
    recorder = C3dRecorder(path)
    recorder.open(session())
    recorder.close()
    assert not path.exists() and "no frames, no C3D written" in capsys.readouterr().err
    with pytest.raises(InputError, match=r"cannot write in"):
        C3dRecorder(tmp_path / "missing" / "x.c3d").open(session())


C3D_CHILD = textwrap.dedent("""
    import resource, signal, sys
    import numpy as np
    from runtime.types.pose_frame import PoseFrame, SessionInfo
    from runtime.formats.bvh import load_bvh_motion
    from runtime.sinks.c3d_recorder import C3dRecorder

    motion, _, _ = load_bvh_motion(sys.argv[1])
    names = tuple(f"M{i}" for i in range(41))
    limit = int(sys.argv[3])
    if limit:                                  # a file size limit: writes past it fail, EFBIG
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    recorder = C3dRecorder(sys.argv[2])
    recorder.open(SessionInfo(motion.skeleton, names, 30.0))
    for k in range(int(sys.argv[4])):
        markers = np.full((41, 3), 0.001 * (k + 1))     # (0, 0, 0) reads as missing
        recorder.send(PoseFrame(k, k, motion.rot_local[0], motion.pos_local_m[0], markers,
                                markers))
        sys.stdout.write(f"{k + 1}\\n")
        sys.stdout.flush()
    recorder.close()
    print("status", recorder.status.frames_sent, recorder.status.frames_failed,
          recorder.status.outages, flush=True)
""")


def _c3d_child(path, limit=0, frames=10 ** 9):
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT), OPENBLAS_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-c", C3D_CHILD, str(TAKE), str(path), str(limit),
                             str(frames)], cwd=REPO_ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_c3d_after_kill_9_is_repaired_with_every_frame_sent(tmp_path):
    from runtime.cli import main
    from runtime.sinks.c3d_recorder import journal_path

    path = tmp_path / "killed.c3d"
    child = _c3d_child(path)
    try:
        sent = 0
        for line in child.stdout:
            sent = int(line)
            if sent >= 90:                           # three seconds at 30 fps
                child.send_signal(signal.SIGKILL)
                break
    finally:
        child.kill()
        child.wait(timeout=10)
    rest = child.stdout.read().split()
    sent = int(rest[-1]) if rest else sent
    assert not path.exists() and journal_path(path).exists()
    assert main(["repair-c3d", str(path)]) == 0
    track, _ = read_c3d(path)
    assert sent - 1 <= track.num_frames <= sent + 1          # nothing written is lost
    np.testing.assert_allclose(track.positions_world_m[:, 0, 0],
                               0.001 * np.arange(1, track.num_frames + 1), atol=1e-6)
    assert not journal_path(path).exists()


def test_c3d_write_failure_is_reported_once_and_the_frames_before_kept(tmp_path):
    from runtime.sinks.c3d_recorder import journal_path, repair_c3d

    path = tmp_path / "full.c3d"
    child = _c3d_child(path, limit=40_000, frames=200)   # the journal stops at about 80 frames
    out, err = child.communicate(timeout=60)
    assert child.returncode == 0, err
    sent, failed, outages = (int(v) for v in out.split("status")[1].split())
    assert (sent, failed, outages) == (0, 200, 1)     # no frame reached a C3D
    assert err.count("warning: sink c3d://") == 1, err
    assert "repair-c3d" in err                       # the C3D itself could not be written
    frames = repair_c3d(path)                        # what the journal kept
    assert 60 <= frames < 200
    track, _ = read_c3d(path)
    np.testing.assert_allclose(track.positions_world_m[:, 0, 0],
                               0.001 * np.arange(1, frames + 1), atol=1e-6)
    assert not journal_path(path).exists()


def test_repair_c3d_refuses_what_is_not_a_journal(tmp_path):
    from runtime.sinks.c3d_recorder import journal_path, repair_c3d

    path = tmp_path / "x.c3d"
    with pytest.raises(InputError, match="x.c3d.journal: no such file"):
        repair_c3d(path)
    journal_path(path).write_bytes(b"garbage\n" + bytes(100))
    with pytest.raises(InputError, match="not a pantomap-c3d-journal file"):
        repair_c3d(path)
    journal_path(path).write_bytes(b'{"format": "pantomap-c3d-journal", "fps": 30, '
                                   b'"labels": ["A"]}\n' + bytes(11))
    with pytest.raises(InputError, match="holds no whole frame"):
        repair_c3d(path)
