"""runtime.types.marker_set: the marker set TOML, its example files, bad files."""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest

from runtime.formats.bvh import load_bvh_motion
from runtime.formats.c3d import read_c3d
from runtime.types.marker_set import (MarkerSet, load_marker_set, marker_set_summary,
                                      parse_marker_set)
from solver.errors import InputError
from solver.kinematics import forward_kinematics, points_world

from conftest import REPO_ROOT

TAKE = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
MARKERSETS = REPO_ROOT / "recordings" / "markersets"
SIX = MARKERSETS / "six_joint_centres.toml"
CMU41 = MARKERSETS / "cmu41.toml"
SIX_JOINTS = ("Hips", "Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot")
CMU41_LABELS = (
    "LFHD RFHD LBHD RBHD C7 T10 CLAV STRN RBAC LFWT RFWT LBWT RBWT "
    "LSHO LUPA LELB LFRM LWRA LWRB LFIN RSHO RUPA RELB RFRM RWRA RWRB RFIN "
    "LTHI LKNE LSHN LANK LHEE LMT5 LTOE RTHI RKNE RSHN RANK RHEE RMT5 RTOE").split()
C3D_FILES = ["cmu_02_05.c3d", "cmu_dribble_shoot_basketball.c3d"]


@pytest.fixture(scope="module")
def skeleton():
    motion, _, _ = load_bvh_motion(TAKE)
    return motion.skeleton


# --- the example files ------------------------------------------------------------------------

def test_six_joint_centres_example(skeleton):
    ms = load_marker_set(SIX, skeleton)
    np.testing.assert_array_equal(ms.names, SIX_JOINTS)
    np.testing.assert_array_equal(ms.joints, [skeleton.index(n) for n in SIX_JOINTS])
    np.testing.assert_array_equal(ms.offsets_m, np.zeros((6, 3)))
    np.testing.assert_equal(ms.source, str(SIX))


def test_cmu41_example_has_the_cmu_labels(skeleton):
    ms = load_marker_set(CMU41, skeleton)
    np.testing.assert_equal(ms.num_markers, 41)
    np.testing.assert_equal(sorted(ms.names), sorted(CMU41_LABELS))
    norms = np.linalg.norm(ms.offsets_m, axis=1)
    np.testing.assert_array_less(norms, 0.5)                     # metres, not millimetres
    np.testing.assert_array_less(0.02, norms)                   # skin markers, off the joint


def test_cmu41_example_is_left_right_symmetric(skeleton):
    """Every L* marker has an R* mirror on the mirrored joint with x negated (RBAC, the one
    asymmetric marker, has none)."""
    ms = load_marker_set(CMU41, skeleton)
    names = skeleton.names

    def mirror_joint(name: str) -> str:
        for a, b in (("Left", "Right"), ("LHip", "RHip"), ("LThumb", "RThumb")):
            if name.startswith(a):
                return b + name[len(a):]
        return name

    for i, label in enumerate(ms.names):
        if not label.startswith("L"):
            continue
        j = ms.index("R" + label[1:])
        np.testing.assert_equal(names[ms.joints[j]], mirror_joint(names[ms.joints[i]]))
        np.testing.assert_array_equal(ms.offsets_m[j], ms.offsets_m[i] * [-1, 1, 1])
    np.testing.assert_equal(names[ms.joints[ms.index("RBAC")]], "Spine1")


def test_cmu41_labels_match_the_real_c3d_files(mocap_dir, skeleton):
    ms = load_marker_set(CMU41, skeleton)
    for name in C3D_FILES:
        track, _ = read_c3d(mocap_dir / "c3d" / name)
        np.testing.assert_equal(sorted(track.labels), sorted(ms.names))


#: Markers on one rigid body part, whose distances do not depend on the pose.
RIGID_GROUPS = [("LFHD", "RFHD", "LBHD", "RBHD"), ("LFWT", "RFWT", "LBWT", "RBWT"),
                ("LWRA", "LWRB"), ("RWRA", "RWRB"),
                ("LANK", "LHEE", "LMT5", "LTOE"), ("RANK", "RHEE", "RMT5", "RTOE")]


def test_cmu41_offsets_agree_with_real_marker_spacing(mocap_dir, skeleton):
    """The hand-set offsets put the markers of a rigid body part as far apart as the real CMU
    subjects wear them: within 3 cm of the median distance in the dev C3Ds (different subjects
    from the bundled skeleton's, hence the slack)."""
    ms = load_marker_set(CMU41, skeleton)
    j = skeleton.num_joints
    rot, pos = forward_kinematics(skeleton.parents, np.broadcast_to(np.eye(3), (j, 3, 3)),
                                  skeleton.offsets_m)
    rest = points_world(rot, pos, ms.joints, ms.offsets_m)
    tracks = [read_c3d(mocap_dir / "c3d" / name)[0] for name in C3D_FILES]
    for group in RIGID_GROUPS:
        for a, b in itertools.combinations(group, 2):
            ours = np.linalg.norm(rest[ms.index(a)] - rest[ms.index(b)])
            real = np.mean([np.nanmedian(np.linalg.norm(
                t.positions_world_m[:, t.index(a)] - t.positions_world_m[:, t.index(b)],
                axis=-1)) for t in tracks])
            np.testing.assert_allclose(ours, real, atol=0.03, err_msg=f"{a}-{b}")


def test_summary(skeleton):
    text = marker_set_summary(load_marker_set(CMU41, skeleton), skeleton)
    lines = text.splitlines()
    np.testing.assert_equal(lines[0], f"marker set {CMU41}: 41 markers on 23 joints")
    np.testing.assert_equal(len(lines), 42)
    lfwt = next(ln for ln in lines if ln.split()[0] == "LFWT")
    np.testing.assert_equal(lfwt.split(), ["LFWT", "Hips", "+", "(0.135,", "0,", "0.1)", "m"])
    six = marker_set_summary(load_marker_set(SIX, skeleton), skeleton).splitlines()
    np.testing.assert_equal(six[1].split(), ["Hips", "Hips"])


# --- parsing ----------------------------------------------------------------------------------

def test_order_default_offset_and_index(skeleton):
    ms = parse_marker_set('[markers.B]\njoint = "Head"\n[markers.A]\njoint = "Hips"\n'
                          'offset = [0.1, -0.2, 3e-2]\n', skeleton, "m.toml")
    np.testing.assert_array_equal(ms.names, ["B", "A"])
    np.testing.assert_array_equal(ms.joints, [skeleton.index("Head"), 0])
    np.testing.assert_array_equal(ms.offsets_m, [[0, 0, 0], [0.1, -0.2, 0.03]])
    np.testing.assert_equal(ms.index("A"), 1)
    with pytest.raises(KeyError, match="unknown marker 'C'.*B, A"):
        ms.index("C")
    with pytest.raises(ValueError):
        ms.offsets_m[0, 0] = 1.0                                 # frozen arrays


def test_integer_offsets_and_bom(tmp_path, skeleton):
    path = tmp_path / "bom.toml"
    path.write_bytes('\ufeff[markers.X]\njoint = "Head"\noffset = [0, 1, 0]\n'.encode())
    ms = load_marker_set(path, skeleton)
    np.testing.assert_array_equal(ms.offsets_m, [[0.0, 1.0, 0.0]])


OK_MARKER = '[markers.LFWT]\njoint = "Hips"\noffset = [0.1, 0.0, 0.1]\n'
BAD_FILES = [
    ("", "markers is required"),
    ("# nothing but a comment\n", "markers is required"),
    ("[markers]\n", "no markers"),
    ("markers = 3\n", "markers must be written as [markers.NAME] tables"),
    ('[markers]\nLFWT = "Hips"\n', "[markers.LFWT]: must be a table"),
    ('[markers.LFWT]\njoint = "LeftHnad"\n', "[markers.LFWT]: unknown joint 'LeftHnad'; this "
                                             "skeleton has: Hips, LHipJoint"),
    ('[markers.LFWT]\nofset = [0, 0, 0]\njoint = "Hips"\n',
     "[markers.LFWT]: unknown key 'ofset' in this table (did you mean 'offset'?)"),
    (OK_MARKER + '[marker.RFWT]\njoint = "Hips"\n',
     "unknown key 'marker' at the top level (did you mean 'markers'?)"),
    ('version = 1\n' + OK_MARKER, "unknown key 'version' at the top level"),
    ('[markers.LFWT.inner]\njoint = "Hips"\n', "[markers.LFWT]: unknown key 'inner'"),
    ("[markers.LFWT]\noffset = [0, 0, 0]\n", "[markers.LFWT]: joint is required"),
    ("[markers.LFWT]\njoint = 3\n", "[markers.LFWT]: joint must be a non-empty string, got 3"),
    ('[markers.LFWT]\njoint = ""\n', "joint must be a non-empty string"),
    ('[markers.LFWT]\njoint = "Hips"\noffset = [0, 0]\n',
     "[markers.LFWT]: offset must be a list of 3 numbers, got [0, 0]"),
    ('[markers.LFWT]\njoint = "Hips"\noffset = 0.1\n', "offset must be a list of 3 numbers"),
    ('[markers.LFWT]\njoint = "Hips"\noffset = [nan, 0, 0]\n',
     "each value of offset must be a finite number, got nan"),
    ('[markers.LFWT]\njoint = "Hips"\noffset = [0, -inf, 0]\n', "must be a finite number"),
    ('[markers.LFWT]\njoint = "Hips"\noffset = ["a", 0, 0]\n',
     "each value of offset must be a number, got the string 'a'"),
    ('[markers.LFWT]\njoint = "Hips"\noffset = [true, 0, 0]\n', "must be a number, got true"),
    ('[markers." LFWT"]\njoint = "Hips"\n', "white space"),
    ('[markers.""]\njoint = "Hips"\n', "a marker name must be non-empty"),
    (OK_MARKER + OK_MARKER, "invalid TOML"),                    # the same table twice
    ('[markers.LFWT]\njoint = "Hips\n', "invalid TOML"),
]


@pytest.mark.parametrize("text, fragment", BAD_FILES)
def test_bad_files(tmp_path, skeleton, text, fragment):
    path = tmp_path / "set.toml"
    path.write_text(text)
    # one InputError, naming the file (and the line of a TOML syntax error), then the problem
    with pytest.raises(InputError, match=rf"^{re.escape(str(path))}(:line \d+)?: .*"
                                         rf"{re.escape(fragment)}"):
        load_marker_set(path, skeleton)


def test_toml_syntax_errors_carry_the_line(tmp_path, skeleton):
    path = tmp_path / "set.toml"
    path.write_text(OK_MARKER + OK_MARKER)
    with pytest.raises(InputError) as info:
        load_marker_set(path, skeleton)
    np.testing.assert_equal(info.value.line, 4)


def test_unreadable_files(tmp_path, skeleton):
    with pytest.raises(InputError, match="no such file"):
        load_marker_set(tmp_path / "missing.toml", skeleton)
    with pytest.raises(InputError, match="is a directory"):
        load_marker_set(tmp_path, skeleton)
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'# caf\xe9\n[markers.A]\njoint = "Hips"\n')
    with pytest.raises(InputError, match=r"not UTF-8 text.*0xe9") as info:
        load_marker_set(latin, skeleton)
    np.testing.assert_equal(info.value.line, 1)


def test_marker_set_validates_its_fields():
    ok = dict(names=("A", "B"), joints=[0, 1], offsets_m=np.zeros((2, 3)))
    MarkerSet(**ok)
    for change in ({"names": ()}, {"names": ("A", "A")}, {"names": ("A", "")},
                   {"names": ("A", "B ")}, {"joints": [0]}, {"joints": [0, -1]},
                   {"offsets_m": np.zeros((2, 2))},
                   {"offsets_m": [[0, 0, 0], [np.nan, 0, 0]]}):
        with pytest.raises(ValueError):
            MarkerSet(**{**ok, **change})
