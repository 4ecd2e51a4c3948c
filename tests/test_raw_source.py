"""An OAK-D's workflow without the device: raw recordings of the synthetic rig in the cameras'
own frame (as a device's stored calibration gives them), an L-frame take put through
``pantomap calibrate l-frame --recording``, and the walk replayed live through
``--source raw:DIR?calibration=world.toml``."""

from __future__ import annotations

import json
import time
from dataclasses import replace

import cv2
import numpy as np
import pytest

from capture.calibration_file import read_calibration, write_calibration
from capture.depthai_source import ReplayPairSource
from capture.raw_recording import RawRecorder, open_raw_recording
from capture.synthetic_rig import RigSettings, render_spots, render_views, take_from_motion
from capture.world_alignment import align_cameras, world_is_the_camera
from runtime.cli import main
from runtime.formats.bvh import load_bvh_motion
from runtime.formats.c3d import read_c3d
from runtime.types.marker_set import load_marker_set
from runtime.cameras.record import record_for
from solver.kinematics import forward_kinematics

from conftest import REPO_ROOT

TAKE = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
CMU41 = REPO_ROOT / "recordings" / "markersets" / "cmu41.toml"
MODEL = REPO_ROOT / "runtime" / "data" / "default_model.npz"
#: The L-frame's arms from its corner: +X 0.5 m, +Z 0.3 m.
ARMS_M = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.3]])


def _u8(image) -> np.ndarray:
    return np.clip(image, 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def device(tmp_path_factory):
    """Two raw recordings whose calibration is the cameras in camera 0's own frame: an
    L-frame on the floor by the performer's start, then the rest pose and the walk."""
    out = tmp_path_factory.mktemp("device")
    motion, _, _ = load_bvh_motion(TAKE)
    markers = load_marker_set(CMU41, motion.skeleton)
    take = take_from_motion(motion.frames(0, 30), markers, replace(RigSettings(),
                                                                   transition_s=0.5))
    own_frame = align_cameras(take.cameras, np.linalg.inv(take.cameras[0].world2cam))
    size = take.cameras[0].size
    root = take.motion.pos_local_m[0, 0]
    l_frame = np.array([root[0], 0.0, root[2]]) + ARMS_M
    with RawRecorder(out / "l_frame", take.fps, size, "depthai:TEST", own_frame) as rec:
        views = []
        for cam in take.cameras:
            px = cv2.projectPoints(l_frame, cam.rotation, cam.translation, cam.matrix,
                                   cam.distortions)[0].reshape(-1, 2)
            views.append(_u8(render_spots(size, px, np.full(3, 1.5), np.full(3, 250.0))))
        for i in range(6):
            rec.write(1_000_000_000 + i * 33_333_333, i, *views)
    rng = np.random.default_rng(0)
    with RawRecorder(out / "take", take.fps, size, "depthai:TEST", own_frame) as rec:
        for i in range(take.num_frames):
            images, _ = render_views(take, i, rng)
            rec.write(int(take.timestamps_ns[i]), i, *images)
    return out, take, l_frame


def test_the_device_frame_is_flagged_and_the_l_frame_puts_it_in_the_world(device, tmp_path):
    folder, take, l_frame = device
    stored = open_raw_recording(folder / "take").calibration
    assert world_is_the_camera(stored[0]) and not world_is_the_camera(take.cameras[0])
    world = tmp_path / "world.toml"
    assert main(["calibrate", "l-frame", "--recording", str(folder / "l_frame"), "--out",
                 str(world), "--quiet"]) == 0
    got = read_calibration(world)
    assert got.metadata["world"] == "L-frame"
    for cam, truth in zip(got.cameras, take.cameras):      # the L-frame's world: corner origin
        np.testing.assert_allclose(cam.centre_world_m, truth.centre_world_m - l_frame[0],
                                   atol=0.01)


def test_a_raw_recording_replays_live_in_the_l_frames_world(device, tmp_path, capsys):
    folder, take, l_frame = device
    world = tmp_path / "world.toml"
    assert main(["calibrate", "l-frame", "--recording", str(folder / "l_frame"), "--out",
                 str(world), "--quiet"]) == 0
    out, stats = tmp_path / "live.bvh", tmp_path / "stats.json"
    assert main(["live", "--model", str(MODEL), "--skeleton", str(TAKE), "--markers",
                 str(CMU41), "--source", f"raw:{folder / 'take'}?calibration={world}",
                 "--record", str(out), "--stats", str(stats), "--quiet"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert json.loads(stats.read_text())["frames_out"] == take.num_frames
    solved, _, _ = load_bvh_motion(out)
    skel = take.motion.skeleton
    _, p_solved = forward_kinematics(skel.parents, solved.rot_local, solved.pos_local_m)
    _, p_truth = forward_kinematics(skel.parents, take.motion.rot_local,
                                    take.motion.pos_local_m)
    after = slice(int(0.5 * take.fps), None)
    error = np.linalg.norm(p_solved[after] - (p_truth[after] - l_frame[0]), axis=-1)
    assert np.median(error) < 0.05                     # the recording -> labels -> a body


def test_triangulate_labels_a_raw_recording_in_the_world(device, tmp_path):
    folder, take, l_frame = device
    world = tmp_path / "world.toml"
    assert main(["calibrate", "l-frame", "--recording", str(folder / "l_frame"), "--out",
                 str(world), "--quiet"]) == 0
    out = tmp_path / "markers.c3d"
    assert main(["triangulate", "--source", f"raw:{folder / 'take'}?calibration={world}",
                 "--markers", str(CMU41), "--skeleton", str(TAKE), "--out", str(out),
                 "--quiet"]) == 0
    track, _ = read_c3d(out)
    after = slice(int(0.5 * take.fps), None)                 # after the rest-pose bootstrap
    error = np.linalg.norm(track.positions_world_m[after]
                           - (take.markers_world_m[after] - l_frame[0]), axis=-1)
    seen = ~np.isnan(error)
    assert seen.mean() > 0.6
    assert np.median(error[seen]) < 0.003              # labelled right, in the L-frame's world
    assert main(["triangulate", "--source", f"raw:{folder / 'take'}", "--videos", "a", "b",
                 "--markers", str(CMU41), "--skeleton", str(TAKE), "--out", str(out)]) == 2


def test_the_devices_own_frame_is_warned_about(device, tmp_path, capsys):
    folder, _, _ = device
    assert main(["live", "--model", str(MODEL), "--skeleton", str(TAKE), "--markers",
                 str(CMU41), "--source", f"raw:{folder / 'take'}", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "left camera's own frame" in err and "calibrate l-frame --recording" in err


def test_bad_raw_sources_fail_with_one_message(device, tmp_path, capsys):
    folder, take, _ = device
    one = tmp_path / "one.toml"
    write_calibration(one, take.cameras[:1])
    small = tmp_path / "small.toml"
    write_calibration(small, [replace(c, size=(320, 240)) for c in take.cameras])
    size = take.cameras[0].size
    with RawRecorder(tmp_path / "bare", take.fps, size, "replay") as rec:    # no calibration
        for i in range(3):
            rec.write(i * 33_333_333, i, *np.zeros((2, size[1], size[0]), np.uint8))
    cases = [(["--source", "raw:"], "give the recording's folder"),
             (["--source", f"raw:{tmp_path / 'absent'}"], "absent"),
             (["--source", f"raw:{folder / 'take'}?calibration={one}"], "two cameras"),
             (["--source", f"raw:{folder / 'take'}?calibration={small}"], "320x240"),
             (["--source", f"raw:{folder / 'take'}?speed=2"], "unknown, repeated or empty"),
             (["--source", f"raw:{tmp_path / 'bare'}"], "holds no calibration"),
             (["--source", f"raw:{folder / 'take'}", "--loop", "2"], "--loop")]
    for extra, message in cases:
        out = tmp_path / "never.bvh"
        assert main(["live", "--model", str(MODEL), "--skeleton", str(TAKE), "--markers",
                     str(CMU41), "--record", str(out), "--quiet", *extra]) == 2, extra
        assert message in capsys.readouterr().err, extra
        assert not out.exists()


def test_record_keeps_the_seconds_asked_for_with_the_calibration(device, tmp_path):
    """``pantomap record`` of a camera spec (here a raw recording replayed): the pairs up to
    the first ``--seconds`` after the first pair, by the cameras' clock, and the cameras."""
    folder, take, _ = device
    again = tmp_path / "again"
    assert main(["record", "--source", f"raw:{folder / 'take'}", "--out", str(again),
                 "--seconds", "0.3", "--quiet"]) == 0
    got = open_raw_recording(again)
    assert got.num_frames == int(np.ceil(0.3 * take.fps)) + 1      # through the first at 0.3 s
    assert got.session["complete"]
    np.testing.assert_array_equal(got.timestamps_ns[:, 0], take.timestamps_ns[:got.num_frames])
    stored = open_raw_recording(folder / "take").calibration
    np.testing.assert_allclose(got.calibration[1].translation, stored[1].translation)
    assert main(["record", "--source", f"raw:{folder / 'take'}", "--out", str(again)]) == 2


def test_record_for_ends_at_ctrl_c(device, tmp_path):
    folder, take, _ = device

    def interrupted():
        for i, pair in enumerate(ReplayPairSource.from_recording(folder / "take")):
            if i == 4:
                raise KeyboardInterrupt
            yield pair

    with RawRecorder(tmp_path / "cut", take.fps, take.cameras[0].size, "raw") as rec:
        assert record_for(interrupted(), rec) == 4
    assert open_raw_recording(tmp_path / "cut").session["complete"]


def test_record_without_a_device_fails_fast(tmp_path, capsys):
    import depthai as dai
    if dai.Device.getAllAvailableDevices():
        pytest.skip("a DepthAI device is attached; this test is for a machine without one")
    start = time.monotonic()
    assert main(["record", "--source", "depthai:", "--out", str(tmp_path / "rec")]) == 2
    assert "no DepthAI device found" in capsys.readouterr().err
    assert time.monotonic() - start < 5.0
    assert not (tmp_path / "rec").exists()
