"""`pantomap calibrate cameras` end to end on synthetic videos of a known rig
(`capture.board_rig`), its bad-view flagging, and its bad inputs."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from capture.board_rig import RIG_BOARD, Renderer, held_poses, true_cameras, write_rig_videos

from capture.calibration import calibrate_intrinsics, flag_bad_views
from capture.calibration_file import read_calibration
from capture.charuco import BoardView, detect_board, make_detector
from runtime.cameras.calibrate import run_calibrate_cameras
from solver.errors import InputError


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    return write_rig_videos(tmp_path_factory.mktemp("rig"))


@pytest.fixture(scope="module")
def calibrated(rig, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "calibration.toml"
    return out, run_calibrate_cameras(rig.videos, out, RIG_BOARD, quiet=True)


def _angle_deg(rot_a, rot_b) -> float:
    return math.degrees(float(np.linalg.norm(cv2.Rodrigues(rot_a @ rot_b.T)[0])))


def test_intrinsics_are_recovered(rig, calibrated):
    _, result = calibrated
    for fit, true in zip(result.intrinsics, rig.cameras):
        k, k_true = fit.matrix, true.matrix
        assert abs(k[0, 0] / k_true[0, 0] - 1) < 0.01
        assert abs(k[1, 1] / k_true[1, 1] - 1) < 0.01
        assert np.all(np.abs(k[:2, 2] - k_true[:2, 2]) < 4.0), k[:2, 2] - k_true[:2, 2]
        assert abs(fit.distortions[0] - true.distortions[0]) < 0.02
        assert fit.rms_px < 0.5


def test_stereo_extrinsics_are_recovered(rig, calibrated):
    _, result = calibrated
    cam0, cam1 = rig.cameras
    true_rel = cam1.world2cam @ np.linalg.inv(cam0.world2cam)  # camera 0 -> camera 1
    stereo = result.stereo[0]
    assert stereo.baseline_m == pytest.approx(0.5, rel=0.01)
    assert _angle_deg(cv2.Rodrigues(stereo.rotation)[0], true_rel[:3, :3]) < 0.5
    assert stereo.rms_px < 0.5
    # without a floor view the world is camera 0's frame
    first, second = result.cameras
    np.testing.assert_array_equal(first.rotation, 0.0)
    np.testing.assert_array_equal(first.translation, 0.0)
    np.testing.assert_allclose(second.translation, stereo.translation)


def test_the_out_of_sync_frame_is_flagged_and_left_out(rig, calibrated):
    _, result = calibrated
    stereo = result.stereo[0]
    assert rig.corrupt_frame in stereo.bad_frames
    assert len(stereo.bad_frames) <= 2
    assert stereo.view_rms_px[rig.corrupt_frame] > 3 * stereo.rms_px


def test_the_written_file_reads_back(calibrated):
    out, result = calibrated
    back = read_calibration(out)
    assert back.metadata["units"] == "m"
    for a, b in zip(back.cameras, result.cameras):
        assert (a.name, a.size) == (b.name, b.size)
        for key in ("matrix", "distortions", "rotation", "translation"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


def test_the_report_lists_errors_and_bad_frames(rig, tmp_path, capsys):
    run_calibrate_cameras(rig.videos, tmp_path / "c.toml", RIG_BOARD, quiet=True)
    text = capsys.readouterr().out
    assert "cam0 (" in text and "cam1 relative to cam0: RMS" in text
    assert f"bad frames (left out): {rig.corrupt_frame} (" in text


def test_floor_board_sets_the_world(rig, tmp_path):
    result = run_calibrate_cameras(rig.videos, tmp_path / "c.toml", RIG_BOARD,
                                   floor=rig.floor, quiet=True)
    assert result.world == "floor board"
    for cam, true in zip(result.cameras, rig.cameras):
        # the true world is the floor board's: Y up at its centre
        np.testing.assert_allclose(cam.centre_world_m, true.centre_world_m, atol=0.02)
        up = cam.rotation_matrix @ [0.0, 1.0, 0.0]
        up_true = true.rotation_matrix @ [0.0, 1.0, 0.0]
        assert math.degrees(math.acos(min(1.0, float(up @ up_true)))) < 0.5
    # the origin (the floor board's centre) as camera 0 sees it, 2.3 m away: within 1 cm with
    # the fitted lens (its principal point is off by 1-3 px; with the true lens, see
    # test_calibration_world, within a few mm)
    origin_in_cam0 = result.cameras[0].translation
    assert np.linalg.norm(origin_in_cam0 - rig.cameras[0].translation) < 0.01


def test_flag_bad_views_by_hand():
    flags = flag_bad_views([0.1, 0.12, 0.11, 0.5, 1.2, 0.09])
    np.testing.assert_array_equal(flags, [False, False, False, False, True, False])
    # all good and tight: nothing below the 1 px floor is flagged
    assert not flag_bad_views([0.05, 0.05, 0.3]).any()
    assert flag_bad_views([0.5, 0.6, 0.55, 2.0]).tolist() == [False, False, False, True]


def test_a_misdetected_view_is_flagged_in_the_intrinsics():
    cam = true_cameras()[0]
    renderer, detector = Renderer(cam, RIG_BOARD), make_detector(RIG_BOARD)
    views = [detect_board(renderer.render(p), detector, i)
             for i, p in enumerate(held_poses(RIG_BOARD, 10, seed=3))]
    bad = views[4]
    noise = np.random.default_rng(0).normal(0, 4.0, bad.image_points_px.shape)
    views[4] = BoardView(bad.frame, bad.ids, bad.object_points_m, bad.image_points_px + noise)
    fit = calibrate_intrinsics(views, cam.size)
    assert fit.bad_frames == (4,)
    assert fit.rms_px < 0.3
    assert fit.matrix[0, 0] == pytest.approx(600.0, rel=0.02)


# --- bad inputs: one InputError each, nothing written ----------------------------------------

def _fails(videos, tmp_path, match, **kwargs):
    out = tmp_path / "c.toml"
    with pytest.raises(InputError, match=match):
        run_calibrate_cameras(videos, out, RIG_BOARD, quiet=True, **kwargs)
    assert not out.exists()
    assert list(tmp_path.glob(".c.toml*")) == []


def test_a_missing_video(rig, tmp_path):
    _fails([rig.videos[0], tmp_path / "nope.mp4"], tmp_path, "nope.mp4: no such file")


def test_an_unreadable_video(rig, tmp_path):
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"this is not a video")
    _fails([rig.videos[0], junk], tmp_path, "junk.mp4: cannot read it as a video")


def test_one_video_is_not_enough(rig, tmp_path):
    _fails([rig.videos[0]], tmp_path, "--videos: need at least two videos")


def test_too_few_board_views(rig, tmp_path):
    from capture.board_rig import write_video
    blank = Renderer(true_cameras()[1], RIG_BOARD).blank()
    empty = write_video(tmp_path / "empty.mp4", [blank] * 5)
    _fails([rig.videos[0], empty], tmp_path, r"empty.mp4: intrinsics: the board was found in "
                                             r"only 0 frames")


def test_a_floor_view_of_another_size(rig, tmp_path):
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.full((240, 320), 128, np.uint8))
    _fails(rig.videos, tmp_path, "small.png: frames are 320x240, camera 0's 640x480",
           floor=small)


def test_a_floor_view_without_the_board(rig, tmp_path):
    grey = tmp_path / "grey.png"
    cv2.imwrite(str(grey), np.full((480, 640), 128, np.uint8))
    _fails(rig.videos, tmp_path, "grey.png: the board .* was not found", floor=grey)


def test_an_output_folder_that_does_not_exist(rig, tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        run_calibrate_cameras(rig.videos, tmp_path / "no" / "c.toml", RIG_BOARD, quiet=True)
