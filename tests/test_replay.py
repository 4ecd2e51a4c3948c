"""capture.replay (the replay source) and runtime.types.frames.MarkerFrame (what it yields)."""

from __future__ import annotations

import re
import time

import ezc3d
import numpy as np
import pytest

from capture.replay import ReplaySource, open_source
from runtime.formats.bvh import load_bvh_motion
from runtime.formats.c3d import read_c3d, write_c3d
from runtime.formats.track import write_track
from runtime.types.frames import MarkerFrame, MarkerObservations
from runtime.types.marker_set import load_marker_set
from runtime.types.markers import MarkerTrack
from solver.errors import InputError
from solver.kinematics import forward_kinematics

from conftest import REPO_ROOT
from synthetic import raw_c3d_file

TAKE = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
MARKERSETS = REPO_ROOT / "recordings" / "markersets"
FRAMES = 12
FPS = 120.0
IN_FILE = ("LeftHand", "EXTRA", "Head")          # file order differs from the set's
GAP = (3, 0)                                    # LeftHand unseen at frame 3


@pytest.fixture(scope="module")
def skeleton():
    motion, _, _ = load_bvh_motion(TAKE)
    return motion.skeleton


@pytest.fixture(scope="module")
def six(skeleton):
    return load_marker_set(MARKERSETS / "six_joint_centres.toml", skeleton)


@pytest.fixture(scope="module")
def known():
    """World positions (Y up, metres) of LeftHand and Head by FK of the bundled take's first
    12 frames, an extra marker the set does not have, and one gap: (FRAMES, 3, 3)."""
    motion, _, _ = load_bvh_motion(TAKE)
    s = motion.skeleton
    _, pos = forward_kinematics(s.parents, motion.rot_local[:FRAMES],
                                motion.pos_local_m[:FRAMES])
    world = np.stack([pos[:, s.index("LeftHand")], pos[:, 0] + [0.3, 0.0, 0.0],
                      pos[:, s.index("Head")]], axis=1)
    world[GAP] = np.nan
    return world


@pytest.fixture(scope="module")
def c3d_path(tmp_path_factory, known):
    path = tmp_path_factory.mktemp("replay") / "take.c3d"
    write_c3d(path, MarkerTrack(IN_FILE, known, FPS, "synthetic"), units="mm", up="z")
    return path


def _expected_in_set_order(known, six):
    out = np.full((FRAMES, six.num_markers, 3), np.nan)
    out[:, six.index("LeftHand")] = known[:, 0]
    out[:, six.index("Head")] = known[:, 2]
    return out


def _run(source):
    frames = list(source)
    return (np.array([f.timestamp_ns for f in frames]), np.array([f.index for f in frames]),
            np.array([f.positions_world_m for f in frames]).reshape(-1, len(source.labels), 3))


# --- MarkerFrame ------------------------------------------------------------------------------

def test_marker_frame_validates_and_freezes():
    pos = np.array([[0.0, 1.0, 2.0], [np.nan, 0.5, 0.0]])
    frame = MarkerFrame(np.int64(5), 0, ("A", "B"), pos)
    np.testing.assert_equal((type(frame.timestamp_ns), frame.timestamp_ns), (int, 5))
    np.testing.assert_array_equal(frame.positions_world_m[1], [np.nan] * 3)   # all-or-nothing
    np.testing.assert_array_equal(frame.observed(), [True, False])
    pos[0, 0] = 9.0                                     # a writable input is copied
    np.testing.assert_equal(frame.positions_world_m[0, 0], 0.0)
    with pytest.raises(ValueError):
        frame.positions_world_m[0, 0] = 1.0
    shared = np.zeros((2, 3))
    shared.setflags(write=False)
    np.testing.assert_equal(MarkerFrame(0, 0, ("A", "B"), shared).positions_world_m is shared,
                            True)                       # read-only float64: kept, not copied
    for bad in (dict(timestamp_ns=1.0), dict(timestamp_ns=True), dict(index=-1),
                dict(index=2.0), dict(labels=("A", "A")), dict(labels=("A", "")),
                dict(positions_world_m=np.zeros((3, 3))),
                dict(positions_world_m=np.zeros((2, 2))),
                dict(positions_world_m=[[np.inf, 0, 0], [0, 0, 0]]), dict(label_epoch=-1),
                dict(label_epoch=1.0)):
        args = dict(timestamp_ns=0, index=0, labels=("A", "B"), positions_world_m=np.zeros((2, 3)))
        with pytest.raises(ValueError):
            MarkerFrame(**{**args, **bad})



def test_marker_observations_validate_and_reach_the_solver_only_for_unseen_markers():
    pos = np.array([[0.0, 1.0, 2.0], [np.nan] * 3, [np.nan] * 3])
    points = np.array([[np.nan] * 3, [1.0, 1.0, 1.0], [np.nan] * 3])
    info = np.full((3, 3, 3), np.nan)
    info[1] = np.diag([1e4, 1e4, 0.0])
    frame = MarkerFrame(0, 0, ("A", "B", "C"), pos, MarkerObservations(points, info))
    markers, information = frame.solver_inputs()
    np.testing.assert_array_equal(markers, [[0.0, 1.0, 2.0], [1.0, 1.0, 1.0], [np.nan] * 3])
    np.testing.assert_array_equal(information[1], info[1])
    np.testing.assert_array_equal(frame.observed(), [True, False, False])   # a ray is no point
    plain = MarkerFrame(0, 0, ("A", "B", "C"), pos)
    assert plain.solver_inputs()[1] is None and plain.solver_inputs()[0] is plain.positions_world_m
    with pytest.raises(ValueError, match="both its point and its information"):
        MarkerObservations(points, np.full((3, 3, 3), np.nan))
    with pytest.raises(ValueError, match="need"):
        MarkerObservations(points[:, :2], info)
    seen_twice = points.copy()
    seen_twice[0] = 0.0
    info_twice = info.copy()
    info_twice[0] = np.eye(3)
    for bad in (MarkerObservations(seen_twice, info_twice),            # A is seen as a point
                MarkerObservations(points[:2], info[:2])):              # not the frame's markers
        with pytest.raises(ValueError, match="observations"):
            MarkerFrame(0, 0, ("A", "B", "C"), pos, bad)

# --- replaying a C3D --------------------------------------------------------------------------

def test_fixture_file_is_z_up_millimetres(c3d_path, known):
    """The synthesised C3D really is what the CMU files are (so the replay converts it)."""
    c3d = ezc3d.c3d(str(c3d_path))
    point = c3d["parameters"]["POINT"]
    np.testing.assert_equal(point["UNITS"]["value"], ["mm"])
    np.testing.assert_equal(point["Y_SCREEN"]["value"], ["+Z"])
    raw = c3d["data"]["points"][:3, 2, :].T                        # Head, (T, 3) file axes
    np.testing.assert_allclose(raw[:, 2], known[:, 2, 1] * 1000.0, atol=1e-3)  # file z = up


def test_c3d_replay_in_set_order_metres_y_up(c3d_path, known, six):
    with ReplaySource(c3d_path, six) as source:
        np.testing.assert_equal(source.missing_labels, ("Hips", "RightHand", "LeftFoot",
                                                        "RightFoot"))
        np.testing.assert_equal(source.unused_labels, ("EXTRA",))
        np.testing.assert_equal((len(source), source.fps, source.up_axis_used),
                                (FRAMES, FPS, "z"))
        np.testing.assert_equal(source.metadata["converted_from"],
                                {"format": "c3d", "units": "mm", "up": "z"})
        frames = list(source)
    np.testing.assert_equal(len(frames), FRAMES)
    positions = np.array([f.positions_world_m for f in frames])
    np.testing.assert_allclose(positions, _expected_in_set_order(known, six), atol=1e-6)
    np.testing.assert_array_equal(np.isnan(positions[:, :, 0]),
                                  np.isnan(_expected_in_set_order(known, six)[:, :, 0]))
    np.testing.assert_array_equal(np.isnan(positions[GAP[0], six.index("LeftHand")]), True)
    np.testing.assert_array_equal([f.index for f in frames], np.arange(FRAMES))
    np.testing.assert_array_equal([f.timestamp_ns for f in frames],
                                  [round(i * 1e9 / 120) for i in range(FRAMES)])
    np.testing.assert_equal(frames[1].timestamp_ns, 8_333_333)
    np.testing.assert_equal(all(f.labels is six.names for f in frames), True)
    np.testing.assert_equal(frames[0].positions_world_m.flags.writeable, False)


def test_pace_none_is_deterministic(c3d_path, six):
    source = ReplaySource(c3d_path, six)
    first, again = _run(source), _run(source)                      # iter() restarts
    other = _run(ReplaySource(c3d_path, six))
    for run in (again, other):
        for a, b in zip(first, run):
            np.testing.assert_array_equal(a, b)


def test_pace_realtime_takes_the_recording_time(c3d_path, six):
    source = ReplaySource(c3d_path, six, pace="realtime")
    start = time.monotonic()
    arrivals = [time.monotonic() - start for _ in source]
    elapsed = time.monotonic() - start
    # frame 11 is due at 11/120 = 0.092 s; generous above (a busy machine), never early
    np.testing.assert_array_less([0.08], [elapsed])
    np.testing.assert_array_less([elapsed], [0.5])
    np.testing.assert_array_less(np.arange(FRAMES) / FPS - 1e-3, arrivals)


def test_loop_repeats_with_increasing_timestamps(c3d_path, six):
    stamps, index, positions = _run(ReplaySource(c3d_path, six, loop=3))
    np.testing.assert_equal(len(stamps), 3 * FRAMES)
    np.testing.assert_array_less(0, np.diff(stamps))
    np.testing.assert_array_equal(index, np.arange(3 * FRAMES))
    interval = round(1e9 / FPS)
    np.testing.assert_equal(stamps[FRAMES], stamps[FRAMES - 1] + interval)
    np.testing.assert_array_equal(stamps[2 * FRAMES:] - stamps[:FRAMES],
                                  2 * (stamps[FRAMES - 1] + interval))
    np.testing.assert_array_equal(positions[2 * FRAMES:], positions[:FRAMES])


def test_c3d_without_up_axis_uses_the_argument(tmp_path, six):
    xyz_file = np.array([[[100.0, 200.0, 1500.0]], [[110.0, 210.0, 1510.0]]])  # Head, mm
    path = raw_c3d_file(tmp_path / "noscreen.c3d", ["Head"], xyz_file, y_screen=None)
    with pytest.raises(InputError, match="does not say which axis is up"):
        ReplaySource(path, six)
    frames = list(ReplaySource(path, six, up="z"))
    np.testing.assert_allclose(frames[0].positions_world_m[six.index("Head")], [0.2, 1.5, 0.1])
    frames = list(ReplaySource(path, six, up="y"))
    np.testing.assert_allclose(frames[0].positions_world_m[six.index("Head")], [0.1, 0.2, 1.5])


# --- replaying a track file -------------------------------------------------------------------

def test_track_replay_keeps_recorded_timestamps(tmp_path, six, known):
    # as a live source produced them: frame 2 came late and holds the latest stamp, frame 3
    # is out of order; the file keeps them, the replay passes them on
    stamps = np.array([5_000_000_000 + d for d in (0, 8_000_000, 900_000_000, 15_000_000)] +
                      [5_000_000_000 + 30_000_000 + i for i in range(FRAMES - 4)],
                      dtype=np.int64)
    path = tmp_path / "live.npz"
    write_track(path, IN_FILE, stamps, known, FPS, {"source": "test"})
    source = open_source(f"replay:{path}", six)
    got, index, positions = _run(source)
    np.testing.assert_array_equal(got, stamps - stamps[0])
    np.testing.assert_allclose(positions, _expected_in_set_order(known, six), atol=0)
    np.testing.assert_equal((source.unused_labels, source.up_axis_used), (("EXTRA",), "y"))
    np.testing.assert_equal(source.metadata, {"source": "test", "units": "m", "up": "y"})
    looped, _, _ = _run(ReplaySource(path, six, loop=2))
    span = (stamps.max() - stamps.min()) + round(1e9 / FPS)
    np.testing.assert_array_equal(looped[FRAMES:], got + span)
    np.testing.assert_array_less(looped[:FRAMES].max(), looped[FRAMES:].min())


def test_track_replay_realtime_follows_recorded_timing(tmp_path, six, known):
    stamps = np.array([0, 60_000_000] + [60_000_000 + i for i in range(1, FRAMES - 1)],
                      dtype=np.int64)               # a 60 ms pause, then a burst
    path = tmp_path / "burst.npz"
    write_track(path, IN_FILE, stamps, known, FPS)
    start = time.monotonic()
    arrivals = [time.monotonic() - start for _ in ReplaySource(path, six, pace="realtime")]
    np.testing.assert_array_less([0.059], arrivals[1:2])
    np.testing.assert_array_less(arrivals[-1], 0.5)


# --- the real CMU files -----------------------------------------------------------------------

def test_real_c3d_files_replay_with_cmu41(mocap_dir, skeleton):
    cmu41 = load_marker_set(MARKERSETS / "cmu41.toml", skeleton)
    for name in ("cmu_02_05.c3d", "cmu_dribble_shoot_basketball.c3d"):
        path = mocap_dir / "c3d" / name
        track, _ = read_c3d(path)
        with open_source(f"replay:{path}", cmu41) as source:
            np.testing.assert_equal((source.missing_labels, source.unused_labels), ((), ()))
            stamps, index, positions = _run(source)
        np.testing.assert_equal(len(stamps), track.num_frames)
        np.testing.assert_array_less(0, np.diff(stamps))
        order = [track.index(n) for n in cmu41.names]
        np.testing.assert_array_equal(positions, track.positions_world_m[:, order])
        # metres, Y up: the head band is above the waist, both at human heights
        head = np.nanmedian(positions[:, cmu41.index("LFHD"), 1])
        waist = np.nanmedian(positions[:, cmu41.index("LFWT"), 1])
        np.testing.assert_array_less([0.7, waist + 0.3], [waist, head])
        np.testing.assert_array_less(head, 2.2)


# --- life cycle and bad input -----------------------------------------------------------------

def test_close_stops_and_refuses_iteration(c3d_path, six):
    source = ReplaySource(c3d_path, six)
    frames = iter(source)
    next(frames)
    source.close()
    np.testing.assert_equal(list(frames), [])
    np.testing.assert_equal(source.closed, True)
    with pytest.raises(ValueError, match="closed"):
        iter(source)
    with ReplaySource(c3d_path, six) as source:
        next(iter(source))
    np.testing.assert_equal(source.closed, True)


def test_no_marker_of_the_set_in_the_file(tmp_path, six):
    path = tmp_path / "other.npz"
    write_track(path, ["LFHD", "RFHD"], [0, 1], np.zeros((2, 2, 3)), 120.0)
    with pytest.raises(InputError, match=f"^{re.escape(str(path))}: none of the 6 markers of "
                                         "the marker set .* is in this file; it has: LFHD, RFHD"):
        ReplaySource(path, six)


@pytest.mark.parametrize("spec, fragment", [
    ("stereo:0,1", "a camera source needs the performer's skeleton"),
    ("depthai:", "a camera source needs the performer's skeleton"),
    ("replya:take.c3d", "unknown source scheme 'replya' (did you mean replay:?)"),
    ("take.c3d", "'take.c3d' is not a source; expected SCHEME:ARGUMENT"),
    ("replay:", "give the file to replay"),
    ("replay:  ", "give the file to replay"),
])
def test_bad_source_specs(six, spec, fragment):
    with pytest.raises(InputError, match=f"^--source: .*{re.escape(fragment)}"):
        open_source(spec, six)


def test_camera_sources_fail_clearly_without_their_hardware(tmp_path, six, monkeypatch):
    from runtime.formats.bvh import load_bvh_motion
    monkeypatch.setenv("DEPTHAI_SEARCH_TIMEOUT", "500")
    skeleton = load_bvh_motion(REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh")[0].skeleton
    with pytest.raises(InputError, match="^--source: .*give the cameras' calibration"):
        open_source("stereo:0,1", six, skeleton=skeleton)
    with pytest.raises(InputError, match="no DepthAI device found"):
        open_source("depthai:", six, skeleton=skeleton)
    with pytest.raises(InputError, match="^--record-raw: only a camera source"):
        open_source("replay:x.npz", six, record_raw=tmp_path / "raw")


def test_bad_files_and_arguments(tmp_path, c3d_path, six):
    missing = tmp_path / "missing.c3d"
    with pytest.raises(InputError, match=f"^{re.escape(str(missing))}: no such file"):
        open_source(f"replay:{missing}", six)
    other = tmp_path / "take.bvh"
    other.write_text("HIERARCHY\n")
    with pytest.raises(InputError, match=f"^{re.escape(str(other))}: unknown recording type "
                                         "'.bvh': expected a .c3d file or a pantomap track"):
        open_source(f"replay:{other}", six)
    broken = tmp_path / "broken.c3d"
    broken.write_bytes(b"not a c3d file at all" * 30)
    with pytest.raises(InputError, match=f"^{re.escape(str(broken))}"):
        ReplaySource(broken, six)
    fake = tmp_path / "fake.npz"
    fake.write_bytes(b"x" * 100)
    with pytest.raises(InputError, match=f"^{re.escape(str(fake))}: not a pantomap-track"):
        ReplaySource(fake, six)
    with pytest.raises(InputError, match="^--pace: must be one of none, realtime, got 'fast'"):
        open_source(f"replay:{c3d_path}", six, pace="fast")
    with pytest.raises(InputError, match="up must be 'y' or 'z'"):
        ReplaySource(c3d_path, six, up="x")
    for loop in (0, -1, 1.5, True):
        with pytest.raises(ValueError):
            ReplaySource(c3d_path, six, loop=loop)
