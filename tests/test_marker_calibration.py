"""Marker offsets measured on the performer (`solver.marker_calibration`): synthetic rest-pose
frames of markers worn off the marker set's offsets, on a standing pose a few degrees off the
rest pose."""

from pathlib import Path

import numpy as np
import pytest

from runtime.types.marker_set import load_marker_set
from runtime.skeleton_file import load_skeleton
from solver.kinematics import forward_kinematics, points_world
from solver.marker_calibration import CalibrationSettings, calibrate_marker_offsets
from solver.rotations import matrix_from_rotvec

REPO = Path(__file__).resolve().parents[1]
SKELETON = load_skeleton(REPO / "recordings" / "takes" / "cmu_05_01.bvh")[0]
MARKERS = load_marker_set(REPO / "recordings" / "markersets" / "cmu41.toml", SKELETON)


def standing_frames(worn_offsets_m, pose_deg, seed=0, frames=15, noise_m=0.001):
    """Frames of the markers at ``worn_offsets_m`` on a pose ``pose_deg`` (per joint and
    axis, random) off the rest pose, turned and moved in the world."""
    rng = np.random.default_rng(seed)
    rotvecs = rng.normal(0, np.radians(pose_deg), (SKELETON.num_joints, 3))
    rotvecs[0] = [0.0, 0.7, 0.0]
    pos = SKELETON.offsets_m.copy()
    pos[0] = [0.3, 0.95, -0.2]
    rot_w, pos_w = forward_kinematics(SKELETON.parents, matrix_from_rotvec(rotvecs), pos)
    markers = points_world(rot_w, pos_w, MARKERS.joints, worn_offsets_m)
    return markers[None] + rng.normal(0, noise_m, (frames,) + markers.shape)


def worn(error_m, seed=1):
    return MARKERS.offsets_m + np.random.default_rng(seed).normal(0, error_m,
                                                                 MARKERS.offsets_m.shape)


def offset_error_m(offsets, truth):
    return float(np.linalg.norm(offsets - truth, axis=1).mean())


def test_markers_on_their_offsets_keep_them():
    cal = calibrate_marker_offsets(SKELETON, MARKERS.joints, MARKERS.offsets_m,
                                   standing_frames(MARKERS.offsets_m, 0.0))
    assert cal.seen.all()
    assert offset_error_m(cal.offsets_m, MARKERS.offsets_m) < 0.002
    assert np.nanmax(cal.residual_m) < 0.003


@pytest.mark.parametrize("error_m, pose_deg", [(0.01, 0.0), (0.02, 0.0), (0.02, 4.0)])
def test_worn_offsets_are_recovered_better_than_the_marker_sets(error_m, pose_deg):
    truth = worn(error_m)
    cal = calibrate_marker_offsets(SKELETON, MARKERS.joints, MARKERS.offsets_m,
                                   standing_frames(truth, pose_deg))
    before = offset_error_m(MARKERS.offsets_m, truth)
    after = offset_error_m(cal.offsets_m, truth)
    assert after < 0.6 * before, f"offset error {before:.4f} -> {after:.4f} m"
    assert np.nanmean(cal.residual_m) < 0.005


def test_a_turned_limb_is_taken_as_a_pose_not_as_offsets():
    """The left arm 8 degrees off the rest pose: its markers all move one way, which the
    rotation explains; the offsets stay near the marker set's."""
    rng = np.random.default_rng(3)
    rotvecs = np.zeros((SKELETON.num_joints, 3))
    rotvecs[SKELETON.index("LeftArm")] = [0.0, 0.0, np.radians(8.0)]
    rot_w, pos_w = forward_kinematics(SKELETON.parents, matrix_from_rotvec(rotvecs),
                                      SKELETON.offsets_m)
    frames = points_world(rot_w, pos_w, MARKERS.joints, MARKERS.offsets_m)[None] + rng.normal(
        0, 0.001, (10, MARKERS.num_markers, 3))
    cal = calibrate_marker_offsets(SKELETON, MARKERS.joints, MARKERS.offsets_m, frames)
    below = np.isin(MARKERS.joints, [SKELETON.index(n) for n in (
        "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LeftHandIndex1", "LThumb")])
    assert below.sum() >= 3
    moved = np.linalg.norm(frames.mean(axis=0) - points_world(*forward_kinematics(
        SKELETON.parents, np.broadcast_to(np.eye(3), rot_w.shape), SKELETON.offsets_m),
        MARKERS.joints, MARKERS.offsets_m), axis=1)
    assert moved[below].mean() > 0.03                    # the arm's markers moved 3+ cm
    assert cal.shift_m[below].mean() < 0.3 * moved[below].mean()


def test_unseen_markers_keep_the_marker_sets_offsets():
    truth = worn(0.02)
    frames = standing_frames(truth, 0.0)
    frames[:, :5] = np.nan
    cal = calibrate_marker_offsets(SKELETON, MARKERS.joints, MARKERS.offsets_m, frames)
    assert not cal.seen[:5].any() and cal.seen[5:].all()
    np.testing.assert_array_equal(cal.offsets_m[:5], MARKERS.offsets_m[:5])
    assert np.isnan(cal.residual_m[:5]).all()


def test_too_few_markers_is_an_error():
    frames = np.full((3, MARKERS.num_markers, 3), np.nan)
    frames[:, :2] = 0.0
    with pytest.raises(ValueError, match="needs at least 3"):
        calibrate_marker_offsets(SKELETON, MARKERS.joints, MARKERS.offsets_m, frames)


def test_settings_are_validated():
    with pytest.raises(ValueError):
        CalibrationSettings(sigma_offset_m=0.0)
    with pytest.raises(ValueError):
        CalibrationSettings(max_iterations=0)


# --- pantomap calibrate markers -------------------------------------------------------------

def subprocess_cli(argv):
    import subprocess
    import sys
    return subprocess.run([sys.executable, "-m", "runtime.cli", *argv], cwd=REPO,
                          capture_output=True, text=True)


def run_cli(*argv):
    return subprocess_cli(["calibrate", "markers", *argv])


def write_worn_track(path, motion, offsets_m, fps=30.0):
    """A track of the cmu41 markers worn at ``offsets_m`` on ``motion``; returns the markers
    (T, M, 3) and the joints' world positions (T, J, 3)."""
    from runtime.formats.track import write_track

    rot_w, pos_w = forward_kinematics(SKELETON.parents, motion.rot_local, motion.pos_local_m)
    markers = points_world(rot_w, pos_w, MARKERS.joints, offsets_m)
    write_track(path, MARKERS.names, (np.arange(len(markers)) * 1e9 / fps).astype(np.int64),
                markers, fps)
    return markers, pos_w


def write_rest_track(path, frames_world_m, fps=30.0, moving_frames=0):
    """A track of the standing frames, then ``moving_frames`` of markers far away (the
    performer walked off: not the rest pose)."""
    from runtime.formats.track import write_track

    moved = frames_world_m[:1] + np.array([2.0, 0.0, 0.0])
    positions = np.concatenate([frames_world_m, np.repeat(moved, moving_frames, axis=0)])
    stamps = (np.arange(len(positions)) * 1e9 / fps).astype(np.int64)
    write_track(path, MARKERS.names, stamps, positions, fps)


def test_cli_writes_the_performers_marker_set_from_the_rest_pose(tmp_path):
    truth = worn(0.02)
    track = tmp_path / "rest.npz"
    write_rest_track(track, standing_frames(truth, 0.0, frames=30), moving_frames=30)
    out = tmp_path / "mine.toml"
    proc = run_cli("--source", f"replay:{track}", "--markers",
                   "recordings/markersets/cmu41.toml", "--skeleton",
                   "recordings/takes/cmu_05_01.bvh", "--out", str(out), "--rest-pose")
    assert proc.returncode == 0, proc.stderr
    assert "41 of 41 markers seen" in proc.stdout and "wrote" in proc.stdout
    mine = load_marker_set(out, SKELETON)
    assert mine.names == MARKERS.names
    np.testing.assert_array_equal(mine.joints, MARKERS.joints)
    # The frames after the first second (markers 2 m away) are not used.
    assert offset_error_m(mine.offsets_m, truth) < 0.6 * offset_error_m(MARKERS.offsets_m, truth)
    assert out.read_text().startswith("# cmu41.toml with its offsets measured")


def test_cli_fits_the_offsets_over_a_walk_with_no_rest_pose(tmp_path):
    """The default: the whole take (the bundled walk, markers worn 2 cm off), solved live
    and fitted with its poses; each marker's distance from its joint (what the markers
    tell, `test_offsets_fitted_over_a_walk_measure_each_markers_distance_from_its_joint`)
    comes closer to the worn one."""
    truth = worn(0.02)
    track = tmp_path / "walk.npz"
    write_worn_track(track, WALK, truth)
    out = tmp_path / "mine.toml"
    proc = run_cli("--source", f"replay:{track}", "--markers",
                   "recordings/markersets/cmu41.toml", "--skeleton",
                   "recordings/takes/cmu_05_01.bvh", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert f"41 of 41 markers seen over {min(WALK.num_frames, 120)} frames" in proc.stdout
    assert "markers' noise" in proc.stdout
    mine = load_marker_set(out, SKELETON)
    length = np.linalg.norm(truth, axis=1)
    before = np.abs(np.linalg.norm(MARKERS.offsets_m, axis=1) - length).mean()
    after = np.abs(np.linalg.norm(mine.offsets_m, axis=1) - length).mean()
    assert after < 0.7 * before, f"distance error {before:.4f} -> {after:.4f} m"
    assert "from the motion of" in out.read_text().splitlines()[1]


@pytest.mark.parametrize("args, words", [
    (["--seconds", "0"], "--seconds: must be a positive number of seconds"),
    (["--markers", "missing.toml"], "missing.toml: no such file"),
    (["--out", "nowhere/mine.toml"], "does not exist"),
])
def test_cli_bad_input_fails_with_one_message_and_writes_nothing(tmp_path, args, words):
    track = tmp_path / "rest.npz"
    write_rest_track(track, standing_frames(MARKERS.offsets_m, 0.0))
    argv = {"--source": f"replay:{track}", "--markers": "recordings/markersets/cmu41.toml",
            "--skeleton": "recordings/takes/cmu_05_01.bvh", "--out": str(tmp_path / "o.toml")}
    argv.update(dict(zip(args[::2], args[1::2])))
    proc = run_cli(*[x for kv in argv.items() for x in kv])
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], proc.stderr
    assert not (tmp_path / "o.toml").exists()


def test_cli_too_few_markers_seen_is_an_error(tmp_path):
    frames = standing_frames(MARKERS.offsets_m, 0.0)
    frames[:, 2:] = np.nan
    track = tmp_path / "rest.npz"
    write_rest_track(track, frames)
    out = tmp_path / "o.toml"
    proc = run_cli("--source", f"replay:{track}", "--markers", "recordings/markersets/cmu41.toml",
                   "--skeleton", "recordings/takes/cmu_05_01.bvh", "--out", str(out))
    assert proc.returncode == 2 and "2 markers seen" in proc.stderr
    assert not out.exists()


def test_marker_set_text_reads_back():
    from runtime.types.marker_set import marker_set_text, parse_marker_set

    text = marker_set_text(MARKERS, SKELETON, "a comment\nsecond line")
    back = parse_marker_set(text, SKELETON)
    assert back.names == MARKERS.names
    np.testing.assert_array_equal(back.joints, MARKERS.joints)
    np.testing.assert_allclose(back.offsets_m, MARKERS.offsets_m, atol=5e-6)
    assert text.startswith("# a comment\n# second line\n")


def test_summary_warns_when_the_performer_was_not_in_the_rest_pose():
    from runtime.cameras.calibrate_markers import calibration_summary

    rotvecs = np.zeros((SKELETON.num_joints, 3))
    for arm, sign in (("LeftArm", -1), ("RightArm", 1)):     # arms down: an A-pose, not a T
        rotvecs[SKELETON.index(arm)] = [0.0, 0.0, sign * np.radians(60.0)]
    rot_w, pos_w = forward_kinematics(SKELETON.parents, matrix_from_rotvec(rotvecs),
                                      SKELETON.offsets_m)
    frames = points_world(rot_w, pos_w, MARKERS.joints, MARKERS.offsets_m)[None]
    cal = calibrate_marker_offsets(SKELETON, MARKERS.joints, MARKERS.offsets_m, frames)
    straight = calibrate_marker_offsets(SKELETON, MARKERS.joints, MARKERS.offsets_m,
                                        standing_frames(worn(0.02), 0.0))
    warned = calibration_summary(cal, MARKERS.names, SKELETON.names)
    assert "warning: LeftArm stood" in warned or "warning: RightArm stood" in warned, warned
    assert "warning" not in calibration_summary(straight, MARKERS.names, SKELETON.names)


# --- pantomap live --calibrate-markers ------------------------------------------------------

def test_live_measures_the_offsets_first_and_solves_every_frame(tmp_path):
    """A second of the rest pose, then the bundled walk, with markers worn 2 cm off: live
    with the offsets measured on that second, over its motion (the default) or as the rest
    pose, follows the walk closer than with the marker set's, and every frame (the standing
    ones too) comes out."""
    import json

    from capture.synthetic_rig import with_rest_pose
    from runtime.cli import main
    from runtime.formats.bvh import load_bvh_motion
    take = REPO / "recordings" / "takes" / "cmu_05_01.bvh"
    truth, lead = with_rest_pose(load_bvh_motion(take)[0].frames(0, 60), 1.0, 0.5)
    track = tmp_path / "take.npz"
    markers, pos_w = write_worn_track(track, truth, worn(0.02))
    errors = {}
    for name, extra in (("marker set", []), ("motion", ["--calibrate-markers", "1"]),
                        ("rest pose", ["--calibrate-markers", "1", "--rest-pose"])):
        out, stats = tmp_path / f"{len(extra)}.bvh", tmp_path / f"{len(extra)}.json"
        assert main(["live", "--model", str(REPO / "runtime" / "data" / "default_model.npz"),
                     "--skeleton", str(take), "--markers",
                     str(REPO / "recordings" / "markersets" / "cmu41.toml"), "--source",
                     f"replay:{track}", "--record", str(out), "--stats", str(stats),
                     "--quiet", *extra]) == 0
        report = json.loads(stats.read_text())
        assert report["frames_out"] == report["frames_in"] == len(markers)
        solved = load_bvh_motion(out)[0]
        pos = forward_kinematics(SKELETON.parents, solved.rot_local, solved.pos_local_m)[1]
        errors[name] = np.linalg.norm(pos[lead:] - pos_w[lead:], axis=-1).mean()
        if extra:
            assert report["marker_calibration"]["frames"] == 30
            assert report["marker_calibration"]["markers_seen"] == MARKERS.num_markers
            assert ("fitted_frames" in report["marker_calibration"]) == (name == "motion")
    assert errors["motion"] < 0.9 * errors["marker set"], errors
    assert errors["rest pose"] < 0.9 * errors["marker set"], errors


def test_live_rest_pose_needs_calibrate_markers():
    proc = subprocess_cli(["live", "--model", "runtime/data/default_model.npz", "--skeleton",
                           "recordings/takes/cmu_05_01.bvh", "--markers",
                           "recordings/markersets/cmu41.toml", "--source",
                           "replay:recordings/takes/cmu_05_01_six.npz", "--rest-pose"])
    assert proc.returncode == 2 and "--rest-pose: " in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_live_calibrate_markers_needs_positive_seconds(tmp_path):
    proc = subprocess_cli(["live", "--model", "runtime/data/default_model.npz", "--skeleton",
                           "recordings/takes/cmu_05_01.bvh", "--markers",
                           "recordings/markersets/cmu41.toml", "--source",
                           "replay:recordings/takes/cmu_05_01_six.npz", "--calibrate-markers",
                           "0"])
    assert proc.returncode == 2
    assert "--calibrate-markers: must be a positive number of seconds" in proc.stderr


# --- over motion (`calibrate_offsets_over_motion`) ------------------------------------------

from runtime.formats.bvh import load_bvh_motion  # noqa: E402
from solver.motion_calibration import (calibrate_offsets_over_motion,  # noqa: E402
                                       motion_frames)

#: No hold on the poses' turns about their start (the default holds them near the live
#: solver's poses), so what the markers alone tell is what the fit tells.
FREE_TURNS_RAD = 10.0

WALK = load_bvh_motion(REPO / "recordings" / "takes" / "cmu_05_01.bvh")[0]
WALK_FRAMES = np.arange(0, WALK.num_frames, 4)            # 38 frames of the walk


def walking_markers(marker_set, offsets_m, seed=0, noise_m=0.002, dropout=0.1):
    """The markers at ``offsets_m`` on the bundled walk (no rest pose anywhere), with noise
    and dropout, and start poses off the truth by 5 degrees per joint and axis and 2 cm."""
    rng = np.random.default_rng(seed)
    rot = WALK.rot_local[WALK_FRAMES]
    rot_w, pos_w = forward_kinematics(WALK.skeleton.parents, rot, WALK.pos_local_m[WALK_FRAMES])
    markers = points_world(rot_w, pos_w, marker_set.joints, offsets_m)
    markers = markers + rng.normal(0, noise_m, markers.shape)
    markers[rng.random(markers.shape[:2]) < dropout] = np.nan
    start_rot = rot @ matrix_from_rotvec(rng.normal(0, np.radians(5), rot.shape[:-1]))
    start_root = WALK.pos_local_m[WALK_FRAMES, 0] + rng.normal(0, 0.02, (len(rot), 3))
    return markers, start_rot, start_root


@pytest.fixture(scope="module")
def walk_fit():
    """(true offsets, the fit over the walk) of the cmu41 markers worn 2 cm off, the poses'
    turns free."""
    truth = worn(0.02)
    markers, start_rot, start_root = walking_markers(MARKERS, truth)
    return truth, calibrate_offsets_over_motion(SKELETON, MARKERS.joints, MARKERS.offsets_m,
                                                markers, start_rot, start_root,
                                                rotation_sigma_rad=FREE_TURNS_RAD)


def test_offsets_fitted_over_a_walk_measure_each_markers_distance_from_its_joint(walk_fit):
    """Markers only tell an offset up to a turn about its joint that the joint's own turn
    undoes (a bone's twist, a head's whole turn: no marker residual sees it), so what the fit
    must recover is what such a turn keeps: each marker's distance from its joint."""
    truth, fit = walk_fit
    length = np.linalg.norm(truth, axis=1)
    before = np.abs(np.linalg.norm(MARKERS.offsets_m, axis=1) - length).mean()
    after = np.abs(np.linalg.norm(fit.offsets_m, axis=1) - length).mean()
    assert after < 0.7 * before, f"distance error {before:.4f} -> {after:.4f} m"
    assert abs(fit.marker_sigma_m - 0.002) < 0.0005          # the noise is measured
    assert np.nanmedian(fit.residual_m) < 0.005
    # the posterior covers the error, the turns no marker sees included
    within = np.linalg.norm(fit.offsets_m - truth, axis=1) <= 2.795 * fit.offset_sigma_m
    assert within.mean() >= 0.85, within.mean()


def test_six_markers_on_a_body_are_refused_as_under_determined():
    six = load_marker_set(REPO / "recordings" / "markersets" / "six_joint_centres.toml",
                          SKELETON)
    markers, start_rot, start_root = walking_markers(six, six.offsets_m)
    with pytest.raises(ValueError, match="under-determined"):
        calibrate_offsets_over_motion(SKELETON, six.joints, six.offsets_m, markers, start_rot,
                                      start_root)


def test_a_head_marker_turns_with_the_head_and_is_reported_under_determined(walk_fit):
    """Nothing below the head carries a marker, so a turn of the head and of its markers'
    offsets together leaves every marker where it is: the offsets are the prior's."""
    _, fit = walk_fit
    head = [i for i, n in enumerate(MARKERS.names) if n.endswith("HD")]
    assert head and fit.under_determined[head].all()
    assert (fit.offset_sigma_m[head] > 0.5 * CalibrationSettings().sigma_offset_m).all()


def test_pose_spread_is_each_joints_rms_turn_about_its_mean():
    from solver.motion_calibration import pose_spread_rad
    still = np.broadcast_to(matrix_from_rotvec(np.full((4, 3), 0.3)), (6, 4, 3, 3))
    joints = [1, 2, 3]
    assert pose_spread_rad(still, joints) == pytest.approx(0.0, abs=1e-7)
    swing = np.zeros((6, 4, 3))
    swing[:, 1, 0] = 0.2 * np.array([1, -1, 1, -1, 1, -1])     # +-0.2 rad about x: RMS 0.2
    swing[:, 2, 2] = 0.4 * np.array([1, -1, 1, -1, 1, -1])
    swing[:, 3, 1] = 0.1 * np.array([1, -1, 1, -1, 1, -1])
    # 0.1, 0.2, 0.4: the 90th percentile
    assert pose_spread_rad(matrix_from_rotvec(swing), joints) == pytest.approx(0.36)


def test_a_still_stretch_is_warned_of_and_a_walk_is_not(walk_fit):
    """Standing frames give the fit over motion nothing to tell offsets from poses by."""
    from runtime.cameras.calibrate_markers import calibration_summary
    truth = worn(0.02)
    markers = standing_frames(truth, 3.0, frames=30)
    start_rot = np.broadcast_to(np.eye(3), (30, SKELETON.num_joints, 3, 3))
    start_root = np.tile([0.3, 0.95, -0.2], (30, 1))
    still = calibrate_offsets_over_motion(SKELETON, MARKERS.joints, MARKERS.offsets_m, markers,
                                          start_rot, start_root)
    assert still.still
    assert "hardly moved" in calibration_summary(still, MARKERS.names, SKELETON.names)
    _, walk = walk_fit
    assert not walk.still
    assert "hardly moved" not in calibration_summary(walk, MARKERS.names, SKELETON.names)


def test_motion_frames_are_capped_and_spread_over_the_take():
    assert list(motion_frames(5)) == [0, 1, 2, 3, 4]
    picked = motion_frames(10_000, cap=120)
    assert len(picked) == 120 and picked[0] == 0 and picked[-1] == 9_999


def test_a_c3d_readers_warning_is_one_clean_line(mocap_dir, tmp_path):
    """The real dribble take says Z is up; ``--up y`` is overridden with a warning, which the
    command line prints as one ``pantomap: warning:`` line, without a source line."""
    proc = run_cli("--source", f"replay:{mocap_dir / 'c3d' / 'cmu_dribble_shoot_basketball.c3d'}",
                   "--markers", "recordings/markersets/cmu41.toml", "--skeleton",
                   "recordings/takes/cmu_05_01.bvh", "--out", str(tmp_path / "mine.toml"),
                   "--rest-pose", "--seconds", "0.2", "--up", "y")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines and all(line.startswith("pantomap: warning: ") for line in lines), lines
    assert any("Y_SCREEN" in line for line in lines), lines


# --- bone lengths (``calibrate markers --bones``) and the pose prior ------------------------

def test_bone_lengths_are_fitted_from_a_walk_on_a_generic_skeleton():
    """The markers worn on the bundled walk's own skeleton; the fit starts from that skeleton
    grown 10 % (the body's size) with the legs a further 8 % longer: it brings the bones back
    towards the performer's, says how sure it is, and writes the scale only where fitted."""
    from dataclasses import replace

    markers, start_rot, start_root = walking_markers(MARKERS, MARKERS.offsets_m)
    legs = [SKELETON.index(n) for n in ("LeftLeg", "RightLeg", "LeftFoot", "RightFoot")]
    grown = SKELETON.offsets_m * 1.1
    grown[legs] *= 1.08
    generic = replace(SKELETON, offsets_m=grown)
    fit = calibrate_offsets_over_motion(generic, MARKERS.joints, MARKERS.offsets_m, markers,
                                        start_rot, start_root,
                                        rotation_sigma_rad=FREE_TURNS_RAD, fit_bones=True)
    length = np.linalg.norm(SKELETON.offsets_m, axis=1)
    moving = np.flatnonzero(~np.isnan(fit.bone_scale_sigma))
    assert set(legs) <= set(moving) and 0 not in moving
    before = np.abs(np.linalg.norm(grown, axis=1) - length)[moving].mean()
    fitted = fit.skeleton(generic)
    after = np.abs(np.linalg.norm(fitted.offsets_m, axis=1) - length)[moving].mean()
    assert after < 0.5 * before, f"bone length error {before:.4f} -> {after:.4f} m"
    np.testing.assert_allclose(fit.bone_scale[legs], 1 / (1.1 * 1.08), atol=0.03)
    assert (fit.bone_scale_sigma[moving] > 0).all()
    unfitted = np.setdiff1d(np.arange(SKELETON.num_joints), moving)
    np.testing.assert_array_equal(fitted.offsets_m[unfitted], grown[unfitted])
    # without fit_bones nothing is fitted and the skeleton comes back as it was
    plain = calibrate_offsets_over_motion(SKELETON, MARKERS.joints, MARKERS.offsets_m, markers,
                                          start_rot, start_root)
    assert np.isnan(plain.bone_scale_sigma).all() and (plain.bone_scale == 1).all()


def test_cli_bones_writes_the_performers_skeleton_which_live_reads(tmp_path):
    """``calibrate markers --bones OUT.bvh`` from a skeleton 10 % too big, over two seconds of
    the walk: the written BVH
    has the bundled skeleton's layout, reads back as the fitted skeleton, and is nearer the
    performer's."""
    from runtime.formats.bvh import read_bvh

    truth = worn(0.01)
    track = tmp_path / "walk.npz"
    write_worn_track(track, WALK, truth)
    big = tmp_path / "big.bvh"
    _, template, unit = load_skeleton(REPO / "recordings" / "takes" / "cmu_05_01.bvh")
    from dataclasses import replace

    from runtime.formats.bvh import write_bvh
    from runtime.skeleton_file import skeleton_bvh
    write_bvh(big, skeleton_bvh(replace(SKELETON, offsets_m=SKELETON.offsets_m * 1.1),
                                template, unit))
    out, bones = tmp_path / "mine.toml", tmp_path / "mine.bvh"
    proc = run_cli("--source", f"replay:{track}", "--markers",
                   "recordings/markersets/cmu41.toml", "--skeleton", str(big), "--out", str(out),
                   "--bones", str(bones), "--seconds", "2")
    assert proc.returncode == 0, proc.stderr
    assert "bones fitted" in proc.stdout and f"wrote {out} and {bones}" in proc.stdout
    assert read_bvh(bones).names == template.names
    mine = load_skeleton(bones)[0]
    length = np.linalg.norm(SKELETON.offsets_m, axis=1)
    err = lambda sk: np.abs(np.linalg.norm(sk.offsets_m, axis=1) - length).sum()  # noqa: E731
    assert err(mine) < 0.5 * err(load_skeleton(big)[0])
    load_marker_set(out, mine)


@pytest.mark.parametrize("args, words", [
    (["--bones", "x.npz"], "written as .bvh"),
    (["--bones", "nowhere/x.bvh"], "does not exist"),
    (["--bones", "x.bvh", "--rest-pose"], "without --rest-pose"),
])
def test_cli_bones_bad_input_is_one_line(tmp_path, args, words):
    track = tmp_path / "rest.npz"
    write_rest_track(track, standing_frames(MARKERS.offsets_m, 0.0))
    proc = run_cli("--source", f"replay:{track}", "--markers", "recordings/markersets/cmu41.toml",
                   "--skeleton", "recordings/takes/cmu_05_01.bvh", "--out",
                   str(tmp_path / "o.toml"), *[str(tmp_path / a) if a.endswith("bvh") or
                                               a.endswith("npz") else a for a in args])
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], proc.stderr
    assert not (tmp_path / "o.toml").exists()


def test_skeleton_bvh_reads_back_as_the_skeleton():
    from dataclasses import replace

    from runtime.formats.bvh import format_bvh, infer_unit_m, parse_bvh, skeleton_from_bvh
    from runtime.skeleton_file import skeleton_bvh

    _, template, unit = load_skeleton(REPO / "recordings" / "takes" / "cmu_05_01.bvh")
    stretch = np.linspace(0.9, 1.2, SKELETON.num_joints)[:, None]
    scaled = replace(SKELETON, offsets_m=SKELETON.offsets_m * stretch)
    bvh = parse_bvh(format_bvh(skeleton_bvh(scaled, template, unit)))
    assert bvh.num_frames == 1
    np.testing.assert_allclose(skeleton_from_bvh(bvh, infer_unit_m(bvh)).offsets_m,
                               scaled.offsets_m, atol=1e-12)


def test_the_pose_priors_gradient_is_its_cost_derivative():
    """`_pose_prior_terms` against central differences of its own cost, per frame and joint
    axis (local perturbations ``R_j exp(d)``)."""
    from solver.motion_calibration import _pose_prior_terms, pose_prior_from_model
    from solver.model_file import load_model

    prior = pose_prior_from_model(load_model(REPO / "runtime" / "data" / "default_model.npz"))
    rng = np.random.default_rng(3)
    active = np.arange(0, SKELETON.num_joints, 2)
    rot = matrix_from_rotvec(rng.normal(0, 0.3, (2, SKELETON.num_joints, 3)))
    terms = _pose_prior_terms(prior, active, 2)
    _, block, grad = terms(rot)
    numeric, eps = np.zeros_like(grad), 1e-6
    for i, j in enumerate(active):
        for k in range(3):
            for f in range(2):
                moved = []
                for sign in (1, -1):
                    r = rot.copy()
                    r[f, j] = rot[f, j] @ matrix_from_rotvec(sign * eps * np.eye(3)[k])
                    moved.append(terms(r)[0])
                numeric[f, 3 * i + k] = (moved[0] - moved[1]) / (4 * eps)
    np.testing.assert_allclose(grad, numeric, atol=1e-4 * np.abs(grad).max())
    np.testing.assert_allclose(block, np.swapaxes(block, 1, 2))
    assert (np.linalg.eigvalsh(block) > -1e-9).all()
