"""BVH reading and writing: a hand-made file checked value by value and through FK, exact
round trips, Motion round trips, every real file in the shared data, malformed inputs with
their line numbers, and a fuzz test that nothing but InputError escapes the parser."""

from __future__ import annotations

import csv
import os

import numpy as np

import solver.files
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.formats.bvh import (BvhFile, BvhJoint, bvh_from_motion, format_bvh, infer_unit_m,
                                 load_bvh_motion, motion_from_bvh, parse_bvh, read_bvh,
                                 skeleton_from_bvh, write_bvh)
from solver.conventions import METRES_PER_CM, METRES_PER_CMU_ASF_UNIT, METRES_PER_INCH
from solver.errors import InputError
from solver.kinematics import forward_kinematics
from solver.rotations import geodesic_angle, matrix_about_axis

# Three joints: Hips (6 channels, ZYX), Chest (ZXY order), Head (one channel, an End Site).
# CRLF line endings, a tab after "Frames:", mixed indentation and a trailing space.
HAND = "\r\n".join([
    "HIERARCHY",
    "ROOT Hips",
    "{",
    "\tOFFSET 0 0 0",
    "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation ",
    "\tJOINT Chest",
    "  {",
    "\t\tOFFSET 1.0 0 0",
    "\t\tCHANNELS 3 Zrotation Xrotation Yrotation",
    "    JOINT Head",
    "\t\t{",
    "\t\t\tOFFSET 0 2 0",
    "\t\t\tCHANNELS 1 Xrotation",
    "\t\t\tEnd Site",
    "\t\t\t{",
    "\t\t\t\tOFFSET 0 0 0.5",
    "\t\t\t}",
    "\t\t}",
    "\t}",
    "}",
    "MOTION",
    "Frames:\t3",
    "Frame Time: 0.04",
    "0.5 -1.25 3e2 10 20 30 1 2 3 -45",
    "5 0 0 90 0 0 0 90 0 0",
    "0 0 0 0 0 0 90 90 0 0",
]) + "\r\n"


def test_hand_file_values():
    bvh = parse_bvh(HAND)
    assert bvh.names == ("Hips", "Chest", "Head")
    np.testing.assert_array_equal(bvh.parents, [-1, 0, 1])
    np.testing.assert_array_equal([j.offset for j in bvh.joints],
                                  [[0, 0, 0], [1, 0, 0], [0, 2, 0]])
    assert bvh.joints[0].channels == ("Xposition", "Yposition", "Zposition",
                                      "Zrotation", "Yrotation", "Xrotation")
    assert bvh.joints[1].channels == ("Zrotation", "Xrotation", "Yrotation")
    assert bvh.joints[2].channels == ("Xrotation",)
    assert bvh.joints[0].end_site is None and bvh.joints[1].end_site is None
    np.testing.assert_array_equal(bvh.joints[2].end_site, [0, 0, 0.5])
    assert bvh.frame_time_s == 0.04
    np.testing.assert_array_equal(bvh.frames, [[0.5, -1.25, 300, 10, 20, 30, 1, 2, 3, -45],
                                               [5, 0, 0, 90, 0, 0, 0, 90, 0, 0],
                                               [0, 0, 0, 0, 0, 0, 90, 90, 0, 0]])


def test_hand_file_motion_and_fk():
    motion = motion_from_bvh(parse_bvh(HAND), unit_m=1.0)
    assert motion.fps == 25.0
    rz90, rx90 = matrix_about_axis("Z", np.pi / 2), matrix_about_axis("X", np.pi / 2)
    # Frame 0: root rotation Rz(10) @ Ry(20) @ Rx(30); Chest's ZXY: Rz(1) @ Rx(2) @ Ry(3).
    deg = np.radians
    np.testing.assert_allclose(motion.rot_local[0, 0], matrix_about_axis("Z", deg(10))
                               @ matrix_about_axis("Y", deg(20)) @ matrix_about_axis("X", deg(30)),
                               atol=1e-15)
    np.testing.assert_allclose(motion.rot_local[0, 1], matrix_about_axis("Z", deg(1))
                               @ matrix_about_axis("X", deg(2)) @ matrix_about_axis("Y", deg(3)),
                               atol=1e-15)
    np.testing.assert_allclose(motion.rot_local[0, 2], matrix_about_axis("X", deg(-45)),
                               atol=1e-15)
    np.testing.assert_array_equal(motion.pos_local_m[:, 0], [[0.5, -1.25, 300], [5, 0, 0],
                                                             [0, 0, 0]])
    np.testing.assert_array_equal(motion.pos_local_m[:, 1:], np.tile([[1, 0, 0], [0, 2, 0]],
                                                                     (3, 1, 1)))
    rot_world, pos_world = forward_kinematics(motion.skeleton.parents, motion.rot_local,
                                              motion.pos_local_m)
    # Frame 1: Hips at (5,0,0) turned Rz90. Chest = (5,0,0) + Rz90 (1,0,0) = (5,1,0).
    # Chest's ZXY triple (0,90,0) is Rx90: Head = Chest + Rz90 Rx90 (0,2,0) = Chest + Rz90 (0,0,2)
    # = (5,1,2). The end-site tip (0,0,0.5) in Head's frame: Rx90 -> (0,-0.5,0), Rz90 ->
    # (0.5,0,0), so the tip is at (5.5,1,2).
    np.testing.assert_allclose(pos_world[1], [[5, 0, 0], [5, 1, 0], [5, 1, 2]], atol=1e-14)
    tip = pos_world[1, 2] + rot_world[1, 2] @ motion.skeleton.end_sites_m[2]
    np.testing.assert_allclose(tip, [5.5, 1, 2], atol=1e-14)
    # Frame 2: Chest (Z,X,Y) = (90,90,0) is Rz90 @ Rx90: Head = (1,0,0) + Rz90 (0,0,2) = (1,0,2).
    # (The other order, Rx90 @ Rz90, would put Head at (1,0,0) + Rx90 (-2,0,0) = (-1,0,0).)
    np.testing.assert_allclose(pos_world[2], [[0, 0, 0], [1, 0, 0], [1, 0, 2]], atol=1e-14)
    np.testing.assert_allclose(rot_world[2, 1], rz90 @ rx90, atol=1e-15)


def test_skeleton_units():
    skeleton = skeleton_from_bvh(parse_bvh(HAND), unit_m=0.01)
    np.testing.assert_allclose(skeleton.offsets_m, [[0, 0, 0], [0.01, 0, 0], [0, 0.02, 0]])
    np.testing.assert_array_equal(np.isnan(skeleton.end_sites_m[:, 0]), [True, True, False])
    np.testing.assert_allclose(skeleton.end_sites_m[2], [0, 0, 0.005])
    motion = motion_from_bvh(parse_bvh(HAND), unit_m=0.01)
    np.testing.assert_allclose(motion.pos_local_m[1, 0], [0.05, 0, 0])


def _two_joint_file(child_channels: str, child_values: str) -> BvhFile:
    return parse_bvh(f"HIERARCHY\nROOT root\n{{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition "
                     f"Zposition\nJOINT child\n{{\nOFFSET 1 2 3\nCHANNELS {child_channels}\n"
                     f"End Site\n{{\nOFFSET 0 1 0\n}}\n}}\n}}\nMOTION\nFrames: 1\n"
                     f"Frame Time: 0.1\n7 8 9 {child_values}\n")


def test_position_channels_on_a_child_replace_its_offset():
    bvh = _two_joint_file("4 Xposition Yposition Zposition Yrotation", "0 3 0 90")
    motion = motion_from_bvh(bvh, unit_m=1.0)
    np.testing.assert_array_equal(motion.pos_local_m[0], [[7, 8, 9], [0, 3, 0]])
    _, pos_world = forward_kinematics(motion.skeleton.parents, motion.rot_local,
                                      motion.pos_local_m)
    np.testing.assert_allclose(pos_world[0], [[7, 8, 9], [7, 11, 9]], atol=1e-15)
    # The rest skeleton keeps the OFFSET.
    np.testing.assert_array_equal(motion.skeleton.offsets_m[1], [1, 2, 3])


def test_a_single_position_channel_replaces_one_coordinate():
    motion = motion_from_bvh(_two_joint_file("1 Yposition", "-4"), unit_m=1.0)
    np.testing.assert_array_equal(motion.pos_local_m[0, 1], [1, -4, 3])


def test_root_without_position_channels_stays_at_its_offset():
    bvh = parse_bvh("HIERARCHY\nROOT r\n{\nOFFSET 1 2 3\nCHANNELS 1 Yrotation\n}\nMOTION\n"
                    "Frames: 2\nFrame Time: 0.5\n10\n20\n")
    motion = motion_from_bvh(bvh, unit_m=2.0)
    np.testing.assert_array_equal(motion.pos_local_m[:, 0], [[2, 4, 6], [2, 4, 6]])
    np.testing.assert_allclose(motion.rot_local[1, 0], matrix_about_axis("Y", np.radians(20)))


def test_zero_frames_and_whitespace_tolerance():
    text = ("  hierarchy\n\tROOT\tA{ OFFSET\t0 0\t0 CHANNELS 2 xROTATION Yrotation\n"
            "JOINT B { OFFSET 1 2 3 } }\nMOTION\n\nFrames:0\nFrame   Time:\t.5 \n\n")
    bvh = parse_bvh(text)
    assert bvh.names == ("A", "B") and bvh.joints[0].channels == ("Xrotation", "Yrotation")
    assert bvh.frames.shape == (0, 2)
    assert motion_from_bvh(bvh, 1.0).rot_local.shape == (0, 2, 3, 3)
    # A lone CR is whitespace; a file with only CRs uses them as line ends.
    assert parse_bvh(HAND.replace("0.5 -1.25", "0.5\r-1.25")).frames[0, 1] == -1.25
    np.testing.assert_array_equal(parse_bvh(HAND.replace("\r\n", "\r")).frames,
                                  parse_bvh(HAND).frames)


# --- exact round trips -----------------------------------------------------------------------

def _bits(values) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).view(np.uint64)


def assert_same_file(a: BvhFile, b: BvhFile) -> None:
    """Equal structure and bit-identical numbers (so -0.0 differs from 0.0)."""
    assert a.names == b.names
    np.testing.assert_array_equal(a.parents, b.parents)
    assert [j.channels for j in a.joints] == [j.channels for j in b.joints]
    np.testing.assert_array_equal(_bits([j.offset for j in a.joints]),
                                  _bits([j.offset for j in b.joints]))
    assert [j.end_site is None for j in a.joints] == [j.end_site is None for j in b.joints]
    np.testing.assert_array_equal(_bits([j.end_site for j in a.joints if j.end_site is not None]),
                                  _bits([j.end_site for j in b.joints if j.end_site is not None]))
    assert _bits(a.frame_time_s) == _bits(b.frame_time_s)
    assert a.frames.shape == b.frames.shape
    np.testing.assert_array_equal(_bits(a.frames), _bits(b.frames))


def test_exact_round_trip_hand_file():
    bvh = parse_bvh(HAND)
    text = format_bvh(bvh)
    assert_same_file(parse_bvh(text), bvh)
    assert "\tJOINT Chest\n\t{\n\t\tOFFSET 1 0 0\n" in text  # tabs, whole numbers compact
    assert "Frames: 3\nFrame Time: 0.04\n0.5 -1.25 300 10 20 30 1 2 3 -45\n" in text


def test_exact_round_trip_awkward_numbers():
    rng = np.random.default_rng(7)
    frames = rng.normal(size=(50, 10)) * 10.0 ** rng.integers(-300, 300, size=(50, 10))
    frames[0] = [-0.0, 0.0, 5e-324, 1.7976931348623157e308, 1e16, 123456789012345678.0,
                 0.1 + 0.2, -1e-7, 2.0 ** 52, -3.0]
    base = parse_bvh(HAND)
    joints = (BvhJoint("Hips", -1, [-0.0, 1e-300, 1 / 3], base.joints[0].channels, None),) \
        + base.joints[1:]
    bvh = BvhFile(joints, 1 / 120, frames)
    assert_same_file(parse_bvh(format_bvh(bvh)), bvh)


def test_format_refuses_non_finite_values():
    bvh = parse_bvh(HAND)
    with pytest.raises(ValueError, match="non-finite"):
        format_bvh(BvhFile(bvh.joints, bvh.frame_time_s, np.full(bvh.frames.shape, np.nan)))


def test_write_bvh_is_atomic(tmp_path, monkeypatch):
    bvh = parse_bvh(HAND)
    path = tmp_path / "out.bvh"
    write_bvh(path, bvh)
    assert_same_file(read_bvh(path), bvh)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]
    before = path.read_bytes()

    def failing_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(solver.files.os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        write_bvh(path, BvhFile(bvh.joints, 1.0, bvh.frames[:1]))
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]


def _real_files(mocap_dir):
    return {"cmu": mocap_dir / "body/cmu31/walk/cmu_131_09.bvh",
            "bandai": mocap_dir / "body/bandai22/walk/bandai1_walk-left_active_001.bvh",
            "reference": mocap_dir / "reference/cgspeed_mb2008_01_01.bvh"}


@pytest.mark.parametrize("which", ["cmu", "bandai", "reference"])
def test_exact_round_trip_real_files(mocap_dir, which, tmp_path):
    bvh = read_bvh(_real_files(mocap_dir)[which])
    write_bvh(tmp_path / "copy.bvh", bvh)
    assert_same_file(read_bvh(tmp_path / "copy.bvh"), bvh)


# --- Motion round trips --------------------------------------------------------------------

@pytest.mark.parametrize("which", ["cmu", "bandai"])
def test_motion_round_trip_real_files(mocap_dir, which):
    motion, bvh, unit_m = load_bvh_motion(_real_files(mocap_dir)[which])
    written = bvh_from_motion(motion, bvh, unit_m)
    assert written.frame_time_s == bvh.frame_time_s
    again = motion_from_bvh(parse_bvh(format_bvh(written)), unit_m)
    angle = geodesic_angle(motion.rot_local, again.rot_local)
    assert angle.shape == (bvh.num_frames, len(bvh.joints))
    np.testing.assert_array_less(angle, 1e-6)
    np.testing.assert_allclose(again.pos_local_m, motion.pos_local_m, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(again.skeleton.offsets_m, motion.skeleton.offsets_m)


def test_motion_round_trip_changes_unit_and_rate():
    hips, chest, head = parse_bvh(HAND).joints
    joints = (hips, chest, BvhJoint("Head", 1, head.offset, ("Yrotation", "Xrotation",
                                                             "Zrotation"), head.end_site))
    frames = np.random.default_rng(3).uniform(-180, 180, size=(20, 12))
    template = BvhFile(joints, 0.04, frames)
    motion = motion_from_bvh(template, unit_m=0.01)
    motion = type(motion)(motion.skeleton, motion.rot_local, motion.pos_local_m, 60.0)
    written = bvh_from_motion(motion, template, unit_m=0.001)
    assert written.frame_time_s == 1 / 60
    np.testing.assert_allclose(written.frames[:, :3], template.frames[:, :3] * 10, rtol=1e-12)
    again = motion_from_bvh(written, unit_m=0.001)
    np.testing.assert_array_less(geodesic_angle(motion.rot_local, again.rot_local), 1e-6)


def test_bvh_from_motion_refuses_what_it_cannot_write():
    bvh = parse_bvh(HAND)
    motion = motion_from_bvh(bvh, 1.0)
    with pytest.raises(ValueError, match="'Head' has 1 rotation channel"):
        bvh_from_motion(motion, bvh, 1.0)
    other = parse_bvh(HAND.replace("Chest", "Spine"))
    with pytest.raises(ValueError, match="differ"):
        bvh_from_motion(motion_from_bvh(other, 1.0), bvh, 1.0)


# --- units ----------------------------------------------------------------------------------

@pytest.mark.parametrize("height, unit", [(1.75, 1.0), (175.0, 0.01), (1750.0, 0.001),
                                          (69.0, METRES_PER_INCH),
                                          (31.0, METRES_PER_CMU_ASF_UNIT)])
def test_infer_unit_from_height(height, unit):
    text = (f"HIERARCHY\nROOT a\n{{\nOFFSET 0 0 0\nJOINT b\n{{\nOFFSET 0 {height / 2} 0\n"
            f"End Site\n{{\nOFFSET 0 {height / 2} 0\n}}\n}}\n}}\nMOTION\nFrames: 0\n"
            f"Frame Time: 1\n")
    assert infer_unit_m(parse_bvh(text)) == unit


# --- every real file ------------------------------------------------------------------------

def test_every_real_file_loads(mocap_dir):
    with open(mocap_dir / "manifest.csv", newline="") as handle:
        manifest = {row["file"]: row for row in csv.DictReader(handle)}
    paths = sorted(mocap_dir.rglob("*.bvh"))
    assert len(paths) > 100
    expected_unit = {"cmu31": METRES_PER_CMU_ASF_UNIT, "reference": METRES_PER_CMU_ASF_UNIT,
                     "bandai22": METRES_PER_CM}
    found, expected = [], []
    for path in paths:
        bvh = read_bvh(path)
        name = path.relative_to(mocap_dir).as_posix()
        row = manifest[name]
        kind = "reference" if path.parent.name == "reference" else path.parent.parent.name
        found.append((name, bvh.num_frames, len(bvh.joints), bvh.num_channels,
                      bvh.frame_time_s, infer_unit_m(bvh)))
        expected.append((name, int(row["frames"]), int(row["joints"]), int(row["channels"]),
                         float(row["frame_time"]), expected_unit[kind]))
    assert found == expected


def test_real_file_values(mocap_dir):
    files = _real_files(mocap_dir)
    cmu = read_bvh(files["cmu"])
    assert cmu.frames.shape == (2293, 96) and cmu.frame_time_s == 0.0083333
    assert cmu.names[:3] == ("Hips", "LHipJoint", "LeftUpLeg")
    np.testing.assert_array_equal(cmu.joints[2].offset, [1.24777, -1.64261, 0.71711])
    np.testing.assert_array_equal(cmu.joints[5].end_site, [0, -0.0, 1.13491])
    np.testing.assert_array_equal(cmu.frames[0, :6], [-13.1031, 16.9794, -34.4429,
                                                      -0.2454, 8.5947, 9.1317])
    assert all(j.channels == ("Zrotation", "Yrotation", "Xrotation") for j in cmu.joints[1:])
    bandai = read_bvh(files["bandai"])
    assert bandai.frames.shape == (90, 132) and bandai.frame_time_s == 0.0333333
    assert all(j.channels == ("Xposition", "Yposition", "Zposition", "Zrotation",
                              "Xrotation", "Yrotation") for j in bandai.joints)
    np.testing.assert_array_equal(bandai.joints[1].offset, [0.847027, 93.984, -452.225])
    np.testing.assert_array_equal(bandai.frames[0, 6:12], [-266.342, 91.3892, -57.8736,
                                                           82.6268, 63.1825, 8.84804])
    # Below Hips, the position channels restate the OFFSET (to the ~1e-5 of the file's rounding).
    motion = motion_from_bvh(bandai, unit_m=1.0)
    np.testing.assert_allclose(motion.pos_local_m[:, 2:], np.broadcast_to(
        [j.offset for j in bandai.joints[2:]], (90, 20, 3)), rtol=0, atol=1e-4)
    reference = read_bvh(files["reference"])
    assert reference.frames.shape == (2752, 96) and reference.frame_time_s == 0.0083333
    assert "LFingers" in reference.names
    np.testing.assert_array_equal(reference.frames[1, :6], [9.3722, 17.8693, -17.3198,
                                                            -3.2316, -7.597, -2.0168])


# --- malformed input ------------------------------------------------------------------------

VALID = "\n".join([
    "HIERARCHY",                                                                     # 1
    "ROOT Hips",                                                                     # 2
    "{",                                                                             # 3
    "\tOFFSET 0 0 0",                                                                # 4
    "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation",      # 5
    "\tJOINT Chest",                                                                 # 6
    "\t{",                                                                           # 7
    "\t\tOFFSET 1 0 0",                                                              # 8
    "\t\tCHANNELS 3 Zrotation Xrotation Yrotation",                                  # 9
    "\t\tEnd Site",                                                                  # 10
    "\t\t{",                                                                         # 11
    "\t\t\tOFFSET 0 2 0",                                                            # 12
    "\t\t}",                                                                         # 13
    "\t}",                                                                           # 14
    "}",                                                                             # 15
    "MOTION",                                                                        # 16
    "Frames: 2",                                                                     # 17
    "Frame Time: 0.04",                                                              # 18
    "0 0 0 0 0 0 0 0 0",                                                             # 19
    "1 2 3 4 5 6 7 8 9",                                                             # 20
]) + "\n"


def _edit(line: int, new: str) -> str:
    """VALID with 1-based line ``line`` replaced (an empty string blanks it out)."""
    lines = VALID.split("\n")
    lines[line - 1] = new
    return "\n".join(lines)


MALFORMED = [
    ("empty", "", 1, "empty"),
    ("blank", " \n\t\r\n", 1, "empty"),
    ("not bvh", "\x00\x01garbage", 1, "HIERARCHY"),
    ("only HIERARCHY", "HIERARCHY\n", 1, "end of file"),
    ("truncated hierarchy", "\n".join(VALID.split("\n")[:9]), 9, "end of file"),
    ("missing closing brace", _edit(14, ""), 16, "missing '}'"),
    ("missing opening brace", _edit(7, ""), 8, "'{'"),
    ("extra closing brace", _edit(16, "}"), 16, "MOTION"),
    ("unknown keyword", _edit(9, "\t\tCHANELS 3 Zrotation Xrotation Yrotation"), 9, "CHANELS"),
    ("CHANNELS 3 with 2 names", _edit(9, "\t\tCHANNELS 3 Zrotation Xrotation"), 9,
     "2 channel names"),
    ("CHANNELS 2 with 3 names", _edit(9, "\t\tCHANNELS 2 Zrotation Xrotation Yrotation"), 9,
     "CHANNELS"),
    ("bad channel count", _edit(9, "\t\tCHANNELS three Zrotation"), 9, "count"),
    ("too many channels", _edit(9, "\t\tCHANNELS 7 Zrotation"), 9, "count"),
    ("unknown channel", _edit(9, "\t\tCHANNELS 3 Zrotation Wrotation Yrotation"), 9,
     "Wrotation"),
    ("repeated channel", _edit(9, "\t\tCHANNELS 3 Zrotation Zrotation Yrotation"), 9, "twice"),
    ("OFFSET with 2 numbers", _edit(8, "\t\tOFFSET 1 0"), 8, "3 numbers"),
    ("OFFSET not a number", _edit(8, "\t\tOFFSET 1 x 0"), 8, "3 numbers"),
    ("OFFSET nan", _edit(8, "\t\tOFFSET 1 nan 0"), 8, "nan"),
    ("OFFSET inf", _edit(4, "\tOFFSET inf 0 0"), 4, "inf"),
    ("OFFSET overflow", _edit(12, "\t\t\tOFFSET 0 1e999 0"), 12, "1e999"),
    ("second OFFSET", _edit(9, "\t\tOFFSET 1 0 0"), 9, "second OFFSET"),
    ("no OFFSET", _edit(8, ""), 14, "no OFFSET"),
    ("duplicate joint name", _edit(6, "\tJOINT Hips"), 6, "duplicate"),
    ("JOINT without name", _edit(6, "\tJOINT"), 6, "name"),
    ("End without Site", _edit(10, "\t\tEnd"), 11, "Site"),
    ("End Site without OFFSET", _edit(12, ""), 13, "OFFSET"),
    ("second ROOT", _edit(16, "ROOT Other"), 16, "ROOT"),
    ("missing MOTION", _edit(16, ""), 17, "MOTION"),
    ("text after MOTION", _edit(16, "MOTION 5"), 16, "after MOTION"),
    ("missing Frames", _edit(17, "Frame: 2"), 17, "Frames:"),
    ("fractional Frames", _edit(17, "Frames: 2.5"), 17, "whole number"),
    ("negative Frames", _edit(17, "Frames: -1"), 17, "whole number"),
    ("huge Frames", _edit(17, "Frames: " + "9" * 5000), 17, "whole number"),
    ("zero frame time", _edit(18, "Frame Time: 0"), 18, "positive"),
    ("negative frame time", _edit(18, "Frame Time: -0.04"), 18, "positive"),
    ("nan frame time", _edit(18, "Frame Time: nan"), 18, "positive"),
    ("missing Frame Time", _edit(18, ""), 19, "Frame Time:"),
    ("truncated after Frames", "\n".join(VALID.split("\n")[:17]) + "\n", 17, "end of file"),
    ("too few values", _edit(20, "1 2 3 4 5 6 7 8"), 20, "8 values"),
    ("too many values", _edit(20, "1 2 3 4 5 6 7 8 9 10"), 20, "10 values"),
    ("truncated frame line", VALID[:VALID.rindex("5 6")], 20, "4 values"),
    ("word in frame", _edit(20, "1 2 3 4 x 6 7 8 9"), 20, "'x'"),
    ("comma in frame", _edit(19, "0 0 0 0 0 0 0 0 0,5"), 19, "'0,5'"),
    ("nan in frame", _edit(20, "1 2 3 4 nan 6 7 8 9"), 20, "nan"),
    ("inf in frame", _edit(19, "0 0 0 0 0 0 0 -inf 0"), 19, "-inf"),
    ("overflow in frame", _edit(20, "1 2 3 4 5 6 7 8 1e400"), 20, "1e400"),
    ("more frames than declared", _edit(17, "Frames: 1"), 20, "more frame lines"),
    ("fewer frames than declared", _edit(17, "Frames: 3"), 17, "only 2"),
]


@pytest.mark.parametrize("text, line, fragment", [case[1:] for case in MALFORMED],
                         ids=[case[0] for case in MALFORMED])
def test_malformed_input_names_the_line(text, line, fragment):
    with pytest.raises(InputError) as info:
        parse_bvh(text, "bad.bvh")
    assert info.value.line == line
    assert str(info.value).startswith(f"bad.bvh:line {line}: ")
    assert fragment in info.value.reason


def test_valid_base_of_the_malformed_cases_parses():
    assert parse_bvh(VALID).frames.shape == (2, 9)


def test_read_bvh_errors_and_encodings(tmp_path):
    missing = tmp_path / "nope.bvh"
    with pytest.raises(InputError, match="nope.bvh: no such file"):
        read_bvh(missing)
    with pytest.raises(InputError, match="is a directory, not a BVH file"):
        read_bvh(tmp_path)  # a folder
    with pytest.raises(InputError, match="cannot read"):
        read_bvh("bad\x00name.bvh")
    latin = tmp_path / "latin.bvh"
    latin.write_bytes(VALID.replace("Chest", "Br\xfcst").encode("latin-1"))
    assert read_bvh(latin).names == ("Hips", "Br\xfcst")
    utf8 = tmp_path / "utf8.bvh"
    utf8.write_bytes(b"\xef\xbb\xbf" + VALID.replace("Chest", "Br\xfcst").encode("utf-8"))
    assert read_bvh(utf8).names == ("Hips", "Br\xfcst")
    bad = tmp_path / "bad.bvh"
    bad.write_text(_edit(20, "1 2 3"))
    with pytest.raises(InputError) as info:
        read_bvh(bad)
    assert info.value.source == str(bad) and info.value.line == 20


# --- fuzz -----------------------------------------------------------------------------------

_SNIPPETS = st.sampled_from(["{", "}", "\n", "\r", "\t", " ", "-", ".", "e", "0", "9", "1e999",
                             "nan", "JOINT", "End Site", "OFFSET", "CHANNELS 2", "Xrotation",
                             "MOTION", "Frames:", "Frame Time:", "\x00", "\u2028", "é"])


@st.composite
def _mutated(draw) -> str:
    text = HAND if draw(st.booleans()) else VALID
    for _ in range(draw(st.integers(1, 4))):
        lines = text.split("\n")
        kind = draw(st.sampled_from(["delete", "insert", "replace", "truncate", "dup_line",
                                     "drop_line"]))
        at = draw(st.integers(0, len(text)))
        if kind == "delete":
            text = text[:at] + text[at + draw(st.integers(1, 20)):]
        elif kind == "insert":
            text = text[:at] + draw(_SNIPPETS) + text[at:]
        elif kind == "replace":
            text = text[:at] + draw(st.characters(max_codepoint=0x2100)) + text[at + 1:]
        elif kind == "truncate":
            text = text[:at]
        else:
            k = draw(st.integers(0, len(lines) - 1))
            lines[k:k + 1] = [lines[k]] * 2 if kind == "dup_line" else []
            text = "\n".join(lines)
    return text


@settings(max_examples=200, deadline=None, database=None)
@given(_mutated())
def test_fuzz_parser_raises_only_input_error(text):
    try:
        bvh = parse_bvh(text, "fuzz.bvh")
    except InputError as exc:
        assert exc.source == "fuzz.bvh" and exc.line is not None and exc.line >= 1
        return
    assert bvh.frames.shape == (bvh.num_frames, sum(len(j.channels) for j in bvh.joints))
    assert_same_file(parse_bvh(format_bvh(bvh)), bvh)
    motion_from_bvh(bvh, unit_m=1.0)


def test_write_bvh_to_unwritable_folder(tmp_path):
    # write_bvh creates its temporary next to the target: a folder that cannot be written
    # to raises OSError and leaves nothing behind.
    target = tmp_path / "ro"
    target.mkdir()
    os.chmod(target, 0o500)
    try:
        if os.access(target, os.W_OK):
            pytest.skip("running as a user who can write anywhere")
        with pytest.raises(OSError):
            write_bvh(target / "x.bvh", parse_bvh(VALID))
        assert list(target.iterdir()) == []
    finally:
        os.chmod(target, 0o700)
