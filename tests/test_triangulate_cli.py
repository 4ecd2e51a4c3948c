"""Two rendered videos of the synthetic rig -> `pantomap triangulate` -> a C3D, and the same
videos live through `pantomap live --source stereo:...`: the whole camera path on real files."""

import json
from dataclasses import replace

import cv2
import numpy as np
import pytest

from capture.calibration_file import write_calibration
from capture.synthetic_rig import RigSettings, render_views, take_from_motion
from runtime.cli import main
from runtime.formats.bvh import load_bvh_motion
from runtime.formats.c3d import read_c3d
from runtime.types.marker_set import load_marker_set
from solver.kinematics import forward_kinematics

from conftest import REPO_ROOT

TAKE = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
CMU41 = REPO_ROOT / "recordings" / "markersets" / "cmu41.toml"


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    out = tmp_path_factory.mktemp("rig")
    motion, _, _ = load_bvh_motion(TAKE)
    markers = load_marker_set(CMU41, motion.skeleton)
    take = take_from_motion(motion.frames(0, 45), markers,
                            replace(RigSettings(), transition_s=0.5))
    fourcc = cv2.VideoWriter_fourcc(*"FFV1")                # lossless: the dots stay sharp
    writers = [cv2.VideoWriter(str(out / f"cam{i}.mkv"), fourcc, take.fps,
                               take.cameras[i].size, isColor=False) for i in range(2)]
    rng = np.random.default_rng(0)
    for i in range(take.num_frames):
        images, _ = render_views(take, i, rng)
        for writer, image in zip(writers, images):
            writer.write(image)
    for writer in writers:
        writer.release()
    calibration = out / "calibration.toml"
    write_calibration(calibration, take.cameras)
    return out, take, calibration


def test_triangulate_writes_the_labelled_markers(rig, tmp_path):
    folder, take, calibration = rig
    out = tmp_path / "markers.c3d"
    assert main(["triangulate", "--videos", str(folder / "cam0.mkv"), str(folder / "cam1.mkv"),
                 "--calibration", str(calibration), "--markers", str(CMU41),
                 "--skeleton", str(TAKE), "--out", str(out), "--quiet"]) == 0
    track, info = read_c3d(out)
    assert track.positions_world_m.shape == take.markers_world_m.shape
    after = slice(int(0.5 * take.fps), None)                 # after the rest-pose bootstrap
    solved = track.positions_world_m[after]
    truth = take.markers_world_m[after]
    error = np.linalg.norm(solved - truth, axis=-1)
    seen = ~np.isnan(error)
    assert seen.mean() > 0.6
    assert np.median(error[seen]) < 0.002                    # labelled right, to 2 mm
    assert np.mean(error[seen] < 0.02) > 0.97


def test_live_runs_on_the_stereo_videos(rig, tmp_path):
    folder, take, calibration = rig
    stats = tmp_path / "stats.json"
    source = f"stereo:{folder / 'cam0.mkv'},{folder / 'cam1.mkv'}?calibration={calibration}"
    out = tmp_path / "live.bvh"
    assert main(["live", "--model", str(REPO_ROOT / "runtime" / "data" / "default_model.npz"),
                 "--skeleton", str(TAKE), "--markers", str(CMU41), "--source", source,
                 "--stats", str(stats), "--record", str(out), "--quiet"]) == 0
    report = json.loads(stats.read_text())
    assert report["frames_out"] == take.num_frames
    labelling = report["labelling"]                    # the camera labeller's own figures
    assert labelling["frames"] == take.num_frames
    assert 0 < labelling["tracking_frames"] < take.num_frames     # after the bootstrap
    assert labelling["labelled_per_frame"] > 0.6 * len(take.labels)
    assert labelling["merges"] == sum(labelling["merged_withheld"].values())
    solved, _, _ = load_bvh_motion(out)
    truth = take.motion
    skel = truth.skeleton
    _, p_solved = forward_kinematics(skel.parents, solved.rot_local, solved.pos_local_m)
    _, p_truth = forward_kinematics(skel.parents, truth.rot_local, truth.pos_local_m)
    after = slice(int(0.5 * take.fps), None)
    error = np.linalg.norm(p_solved[after] - p_truth[after], axis=-1)
    assert np.median(error) < 0.05                     # cameras -> labels -> a whole body


def test_triangulate_refuses_bad_input(rig, tmp_path, capsys):
    folder, _, calibration = rig
    assert main(["triangulate", "--videos", str(folder / "cam0.mkv"), str(tmp_path / "no.mkv"),
                 "--calibration", str(calibration), "--markers", str(CMU41),
                 "--skeleton", str(TAKE), "--out", str(tmp_path / "m.c3d")]) == 2
    assert "no.mkv: no such file" in capsys.readouterr().err
    assert not (tmp_path / "m.c3d").exists()


@pytest.fixture(scope="module")
def worn_rig(tmp_path_factory):
    """The rig's rest pose and the start of the walk, markers worn 2 cm (per axis) off the
    marker set's offsets."""
    out = tmp_path_factory.mktemp("worn_rig")
    motion, _, _ = load_bvh_motion(TAKE)
    markers = load_marker_set(CMU41, motion.skeleton)
    worn = replace(markers, offsets_m=markers.offsets_m + np.random.default_rng(5).normal(
        0, 0.02, markers.offsets_m.shape))
    take = take_from_motion(motion.frames(0, 10), worn, replace(RigSettings(), transition_s=0.3))
    fourcc = cv2.VideoWriter_fourcc(*"FFV1")
    writers = [cv2.VideoWriter(str(out / f"cam{i}.mkv"), fourcc, take.fps,
                               take.cameras[i].size, isColor=False) for i in range(2)]
    rng = np.random.default_rng(0)
    for i in range(take.num_frames):
        for writer, image in zip(writers, render_views(take, i, rng)[0]):
            writer.write(image)
    for writer in writers:
        writer.release()
    write_calibration(out / "calibration.toml", take.cameras)
    return out, markers, worn


def test_calibrate_markers_from_the_cameras_rest_pose_measures_the_worn_offsets(worn_rig,
                                                                              tmp_path):
    folder, nominal, worn = worn_rig
    out = tmp_path / "mine.toml"
    source = (f"stereo:{folder / 'cam0.mkv'},{folder / 'cam1.mkv'}"
              f"?calibration={folder / 'calibration.toml'}")
    assert main(["calibrate", "markers", "--source", source, "--markers", str(CMU41),
                 "--skeleton", str(TAKE), "--out", str(out), "--seconds", "0.5",
                 "--rest-pose"]) == 0
    mine = load_marker_set(out, load_bvh_motion(TAKE)[0].skeleton)
    moved = np.linalg.norm(mine.offsets_m - nominal.offsets_m, axis=1) > 1e-9
    assert moved.mean() > 0.6                          # the markers both cameras saw
    before = np.linalg.norm(nominal.offsets_m - worn.offsets_m, axis=1)[moved].mean()
    after = np.linalg.norm(mine.offsets_m - worn.offsets_m, axis=1)[moved].mean()
    assert after < 0.7 * before, f"offset error {before:.4f} -> {after:.4f} m"


def test_live_on_the_cameras_measures_the_worn_offsets_first(worn_rig, tmp_path):
    """``live --calibrate-markers`` on a stereo source: the offsets are measured on the rest
    pose's frames, given to the solver and to the source's labeller, and every frame comes
    out."""
    folder, _, _ = worn_rig
    stats = tmp_path / "stats.json"
    source = (f"stereo:{folder / 'cam0.mkv'},{folder / 'cam1.mkv'}"
              f"?calibration={folder / 'calibration.toml'}")
    assert main(["live", "--model", str(REPO_ROOT / "runtime" / "data" / "default_model.npz"),
                 "--skeleton", str(TAKE), "--markers", str(CMU41), "--source", source,
                 "--calibrate-markers", "0.5", "--stats", str(stats), "--quiet"]) == 0
    report = json.loads(stats.read_text())
    frames = cv2.VideoCapture(str(folder / "cam0.mkv")).get(cv2.CAP_PROP_FRAME_COUNT)
    assert report["frames_out"] == report["frames_in"] == int(frames)
    assert report["marker_calibration"]["frames"] == 15
    assert report["marker_calibration"]["markers_seen"] > 0.6 * 41


def test_a_stereo_take_kept_raw_replays_to_the_same_motion(rig, tmp_path):
    """``live --source stereo:... --record-raw DIR``, then ``live --source raw:DIR``: the same
    pairs, timestamps and cameras, so the same motion, frame for frame."""
    folder, take, calibration = rig
    source = f"stereo:{folder / 'cam0.mkv'},{folder / 'cam1.mkv'}?calibration={calibration}"
    live = ["live", "--model", str(REPO_ROOT / "runtime" / "data" / "default_model.npz"),
            "--skeleton", str(TAKE), "--markers", str(CMU41), "--quiet"]
    first, again = tmp_path / "first.bvh", tmp_path / "again.bvh"
    assert main([*live, "--source", source, "--record-raw", str(tmp_path / "raw"),
                 "--record", str(first)]) == 0
    assert main([*live, "--source", f"raw:{tmp_path / 'raw'}", "--record", str(again)]) == 0
    a, b = load_bvh_motion(first)[0], load_bvh_motion(again)[0]
    assert a.num_frames == b.num_frames == take.num_frames
    np.testing.assert_allclose(b.rot_local, a.rot_local, atol=1e-9)
    np.testing.assert_allclose(b.pos_local_m, a.pos_local_m, atol=1e-9)
