"""runtime.offline.constraint_file: the TOML constraint file -> solver.constraints.ConstraintSet."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from runtime.offline.constraint_file import MAX_FRAMES, load_constraints, parse_constraints
from runtime.offline.constraint_summary import constraint_summary
from runtime.formats.bvh import BvhFile, load_bvh_motion, read_bvh, write_bvh
from runtime.formats.c3d import write_c3d
from runtime.types.markers import MarkerTrack
from solver.constraints import (DEFAULT_WEIGHTS, BoneOrientation, ConstraintSet, Contact,
                                Distance, KeyFrames, PartialPose, PointPosition,
                                Projection, Retarget)
from solver.errors import InputError
from solver.kinematics import forward_kinematics, points_world
from solver.skeleton import Skeleton

from conftest import REPO_ROOT
from synthetic import raw_c3d_file

TAKE = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
JUMP = REPO_ROOT / "recordings" / "mocap" / "jump" / "cmu_131_07.bvh"
EXAMPLES = REPO_ROOT / "tests" / "data" / "constraints"
KEY_SOURCE_FRAMES = [0, 24, 48, 72, 96, 119]

ISSUE_EXAMPLE = """\
frames = 120            # length of the motion to synthesise
fps = 30
[keyframes]             # a set of key poses taken from a BVH
bvh = "keys.bvh"        # frame i of this file is the key pose for frames[i]
frames = [0, 24, 48, 72, 96, 119]
[[contact]]
joint = "LeftFoot"
start = 10
end = 25
"""

HEAD = "frames = 120\nfps = 30\n"


# --- fixtures and helpers ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def take():
    return load_bvh_motion(TAKE)[0]


@pytest.fixture(scope="module")
def skeleton(take) -> Skeleton:
    return take.skeleton


def _cut_bvh(path: Path, frames, frame_time_s: float | None = None) -> Path:
    """Some frames of the bundled take as a BVH file (at another frame time if given)."""
    bvh = read_bvh(TAKE)
    write_bvh(path, BvhFile(bvh.joints, frame_time_s or bvh.frame_time_s,
                            bvh.frames[np.asarray(frames)]))
    return path


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def _parse(text: str, skeleton, base_dir: Path) -> ConstraintSet:
    return parse_constraints(text, skeleton, base_dir, "c.toml")


def _rx(deg):
    a = np.radians(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _world_points(motion, joint: str, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    rot_w, pos_w = forward_kinematics(motion.skeleton.parents, motion.rot_local,
                                      motion.pos_local_m)
    j = motion.skeleton.names.index(joint)
    return points_world(rot_w, pos_w, np.array([j]), np.array([offset], float))[:, 0]


# --- the example of the issue -----------------------------------------------------------------

def test_issue_example(tmp_path, take, skeleton):
    _cut_bvh(tmp_path / "keys.bvh", KEY_SOURCE_FRAMES)
    path = _write(tmp_path, "walk.toml", ISSUE_EXAMPLE)
    cs = load_constraints(path, skeleton)
    assert isinstance(cs, ConstraintSet)
    np.testing.assert_equal(cs.num_frames, 120)
    np.testing.assert_equal(cs.fps, 30.0)
    k = cs.keyframes
    assert isinstance(k, KeyFrames)
    np.testing.assert_array_equal(k.frames, KEY_SOURCE_FRAMES)
    np.testing.assert_allclose(k.rot_local, take.rot_local[KEY_SOURCE_FRAMES], atol=1e-12)
    np.testing.assert_allclose(k.root_pos_world_m, take.pos_local_m[KEY_SOURCE_FRAMES, 0],
                               atol=1e-12)
    np.testing.assert_equal(k.weight, DEFAULT_WEIGHTS["keyframe"])
    np.testing.assert_equal(len(cs.contacts), 1)
    c = cs.contacts[0]
    assert isinstance(c, Contact)
    np.testing.assert_equal((c.joint, c.start, c.end), (skeleton.index("LeftFoot"), 10, 25))
    np.testing.assert_array_equal(c.offset_m, [0.0, 0.0, 0.0])
    assert c.ground_height_m is None
    np.testing.assert_equal(c.weight, DEFAULT_WEIGHTS["contact"])
    for kind in ("poses", "positions", "orientations", "joint_angles", "distances",
                 "projections"):
        np.testing.assert_equal(getattr(cs, kind), ())
    assert cs.retarget is None


# --- the example files ------------------------------------------------------------------------

def test_example_walk_keys(take, skeleton):
    cs = load_constraints(EXAMPLES / "walk_keys.toml", skeleton)
    np.testing.assert_equal((cs.num_frames, cs.fps), (120, 30.0))
    np.testing.assert_array_equal(cs.keyframes.frames, [0, 24, 48, 72, 96, 119])
    np.testing.assert_allclose(cs.keyframes.rot_local, take.rot_local[KEY_SOURCE_FRAMES])
    np.testing.assert_equal([(skeleton.names[c.joint], c.start, c.end) for c in cs.contacts],
                            [("RightFoot", 12, 25), ("LeftFoot", 32, 44)])


def test_example_jump_trajectories(skeleton):
    cs = load_constraints(EXAMPLES / "jump_trajectories.toml", skeleton)
    jump = load_bvh_motion(JUMP)[0]
    names = [skeleton.names[p.joint] for p in cs.positions]
    np.testing.assert_equal(names, ["Hips", "LeftHand", "RightHand", "LeftFoot", "RightFoot"])
    for p in cs.positions:
        np.testing.assert_array_equal(p.frames, np.arange(90))
        np.testing.assert_allclose(p.targets_world_m,
                                   _world_points(jump, skeleton.names[p.joint])[:90], atol=1e-12)
    # the root's trajectory is the BVH root's world position
    np.testing.assert_allclose(cs.positions[0].targets_world_m, jump.pos_local_m[:90, 0],
                               atol=1e-12)
    np.testing.assert_equal(len(cs.contacts), 2)


def test_example_everything_uses_every_kind_once(skeleton):
    cs = load_constraints(EXAMPLES / "everything.toml", skeleton)
    assert isinstance(cs.keyframes, KeyFrames) and isinstance(cs.retarget, Retarget)
    for kind in ("poses", "positions", "orientations", "joint_angles", "distances",
                 "projections", "contacts"):
        np.testing.assert_equal(len(getattr(cs, kind)), 1, err_msg=kind)
    np.testing.assert_allclose(cs.retarget.weight, 1 / 2.0 ** 2)      # [sigmas]
    np.testing.assert_allclose(cs.orientations[0].weight, 1 / 0.02 ** 2)  # per constraint
    np.testing.assert_equal(cs.retarget.rot_local.shape, (120, skeleton.num_joints, 3, 3))
    summary = constraint_summary(cs, skeleton.names)
    np.testing.assert_equal(len(summary.splitlines()), 1 + 9)
    for word in ("keyframes", "pose", "position", "orientation", "joint_angle", "distance",
                 "projection", "contact", "retarget", "LeftHand", "Head"):
        assert word in summary


# --- each kind, values by hand ----------------------------------------------------------------

def test_a_sigma_is_the_weight_one_over_its_square(tmp_path, skeleton):
    head = HEAD + "[sigmas]\ncontact = 0.05\n"
    contact = '[[contact]]\njoint = "LeftFoot"\nstart = 0\nend = 3\n'
    cs = _parse(head + contact + contact + "sigma = 0.002\n" + contact + "weight = 8\n",
                skeleton, tmp_path)
    np.testing.assert_allclose([c.weight for c in cs.contacts], [400.0, 250000.0, 8.0])
    lines = constraint_summary(cs, skeleton.names).splitlines()
    assert "(sigma 0.05 m)" in lines[1] and "(sigma 0.002 m)" in lines[2], lines
    default = _parse(HEAD + contact, skeleton, tmp_path)
    np.testing.assert_equal(default.contacts[0].weight, DEFAULT_WEIGHTS["contact"])
    assert "sigma" not in constraint_summary(default, skeleton.names)


@pytest.mark.parametrize("text, message", [
    ('[[contact]]\njoint = "LeftFoot"\nstart = 0\nend = 3\nsigma = 0.01\nweight = 4\n',
     "give sigma or weight"),
    ('[[contact]]\njoint = "LeftFoot"\nstart = 0\nend = 3\nsigma = 0\n',
     "sigma must be positive"),
    ('[[contact]]\njoint = "LeftFoot"\nstart = 0\nend = 3\nsigma = 1e-200\n',
     "too small to be a likelihood's scale"),
    ('[sigmas]\ncontact = 0.01\n[weights]\ncontact = 4.0\n', "in both [weights] and [sigmas]"),
    ('[sigmas]\nkeyframes = 0.01\n', "unknown key 'keyframes'"),
])
def test_bad_sigmas_are_refused(tmp_path, skeleton, text, message):
    with pytest.raises(InputError, match=re.escape(message)):
        _parse(HEAD + text, skeleton, tmp_path)


def test_keyframes_source_frames_and_weight(tmp_path, take, skeleton):
    _cut_bvh(tmp_path / "keys.bvh", range(10))
    cs = _parse(HEAD + '[keyframes]\nbvh = "keys.bvh"\nframes = [5, 50, 7]\n'
                       'source_frames = [9, 0, 3]\nweight = 12.5\n', skeleton, tmp_path)
    np.testing.assert_array_equal(cs.keyframes.frames, [5, 50, 7])
    np.testing.assert_allclose(cs.keyframes.rot_local, take.rot_local[[9, 0, 3]], atol=1e-12)
    np.testing.assert_allclose(cs.keyframes.root_pos_world_m, take.pos_local_m[[9, 0, 3], 0],
                               atol=1e-12)
    np.testing.assert_equal(cs.keyframes.weight, 12.5)


def test_pose_euler_zyx_is_about_x(tmp_path, skeleton):
    cs = _parse(HEAD + '[[pose]]\nframes = [10, 12]\njoints = ["LeftArm", "LeftForeArm"]\n'
                       'euler_deg = [[0, 0, 90], [0, 90, 0]]\norder = "ZYX"\n',
                skeleton, tmp_path)
    p = cs.poses[0]
    assert isinstance(p, PartialPose)
    np.testing.assert_array_equal(p.frames, [10, 12])
    np.testing.assert_array_equal(p.joints, [skeleton.index("LeftArm"),
                                             skeleton.index("LeftForeArm")])
    about_x = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    about_y = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    np.testing.assert_equal(p.rot_local.shape, (2, 2, 3, 3))
    for k in range(2):
        np.testing.assert_allclose(p.rot_local[k, 0], about_x, atol=1e-12)
        np.testing.assert_allclose(p.rot_local[k, 1], about_y, atol=1e-12)
    np.testing.assert_equal(p.weight, DEFAULT_WEIGHTS["pose"])


def test_pose_from_bvh(tmp_path, take, skeleton):
    _cut_bvh(tmp_path / "keys.bvh", range(10))
    cs = _parse(HEAD + '[[pose]]\nstart = 30\nend = 31\njoints = ["Head", "LeftLeg"]\n'
                       'bvh = "keys.bvh"\nsource_frames = [4, 8]\n', skeleton, tmp_path)
    p = cs.poses[0]
    np.testing.assert_array_equal(p.frames, [30, 31])
    cols = [skeleton.index("Head"), skeleton.index("LeftLeg")]
    np.testing.assert_allclose(p.rot_local, take.rot_local[[4, 8]][:, cols], atol=1e-12)
    # default source frames 0, 1, ...
    cs = _parse(HEAD + '[[pose]]\nframe = 3\njoints = ["Head"]\nbvh = "keys.bvh"\n',
                skeleton, tmp_path)
    np.testing.assert_allclose(cs.poses[0].rot_local[:, 0], take.rot_local[[0], cols[0]],
                               atol=1e-12)


def test_position_inline_targets(tmp_path, skeleton):
    cs = _parse(HEAD + '[weights]\nposition = 77.0\n'
                       '[[position]]\njoint = "LeftHand"\noffset = [0.0, 0.1, 0.0]\n'
                       'frame = 40\ntarget = [0.3, 1.2, 0.5]\n'
                       '[[position]]\njoint = "Head"\nstart = 3\nend = 5\n'
                       'targets = [[0, 1, 2], [3, 4, 5], [6, 7, 8]]\nrobust = true\n'
                       'weight = 5\n'
                       '[[position]]\njoint = "Hips"\nframes = [7, 2]\ntarget = [1, 2, 3]\n',
                skeleton, tmp_path)
    a, b, c = cs.positions
    assert isinstance(a, PointPosition)
    np.testing.assert_equal((a.joint, a.robust, a.weight), (skeleton.index("LeftHand"),
                                                             False, 77.0))
    np.testing.assert_array_equal(a.offset_m, [0.0, 0.1, 0.0])
    np.testing.assert_array_equal(a.frames, [40])
    np.testing.assert_array_equal(a.targets_world_m, [[0.3, 1.2, 0.5]])
    np.testing.assert_equal((b.robust, b.weight), (True, 5.0))
    np.testing.assert_array_equal(b.frames, [3, 4, 5])
    np.testing.assert_array_equal(b.targets_world_m, np.arange(9.0).reshape(3, 3))
    np.testing.assert_array_equal(c.frames, [7, 2])
    np.testing.assert_array_equal(c.targets_world_m, [[1, 2, 3], [1, 2, 3]])


def test_position_c3d_mm_z_up_lands_in_metres_y_up_resampled(tmp_path, skeleton):
    # 40 file frames at 120 Hz; file (x, y, z) mm Z-up = (100 + i, 200, 1500) at frame i;
    # world (x, y, z) = file (y, z, x) / 1000. File frame 12 is missing.
    i = np.arange(40.0)
    xyz = np.stack([100 + i, np.full(40, 200.0), np.full(40, 1500.0)], axis=-1)[:, None]
    residuals = np.zeros((40, 1))
    residuals[12] = -1.0
    raw_c3d_file(tmp_path / "take.c3d", ["Sub:LFIN"], xyz, residuals)
    cs = _parse(HEAD + '[[position]]\njoint = "LeftHand"\nstart = 10\nend = 17\n'
                       'c3d = "take.c3d"\nmarker = "LFIN"\nsource_start = 8\nrobust = true\n',
                skeleton, tmp_path)
    p = cs.positions[0]
    np.testing.assert_array_equal(p.frames, np.arange(10, 18))
    k = np.arange(8)
    file_frame = 8 + 4 * k                      # 120 -> 30 Hz, source_start 8 at start 10
    expected = np.stack([np.full(8, 0.2), np.full(8, 1.5), (100 + file_frame) / 1000], axis=-1)
    expected[1] = np.nan                        # file frame 12 is missing
    np.testing.assert_allclose(p.targets_world_m, expected, atol=1e-6)
    np.testing.assert_equal(p.robust, True)


def test_position_c3d_up_key_for_files_without_screen_axes(tmp_path, skeleton):
    xyz = np.tile([[[100.0, 200.0, 1500.0]]], (8, 1, 1))
    raw_c3d_file(tmp_path / "t.c3d", ["M"], xyz, rate=30.0, y_screen=None)
    text = (HEAD + '[[position]]\njoint = "Head"\nstart = 0\nend = 7\nc3d = "t.c3d"\n'
                   'marker = "M"\nup = "{up}"\n')
    z_up = _parse(text.format(up="z"), skeleton, tmp_path).positions[0].targets_world_m
    y_up = _parse(text.format(up="y"), skeleton, tmp_path).positions[0].targets_world_m
    np.testing.assert_allclose(z_up, np.tile([0.2, 1.5, 0.1], (8, 1)), atol=1e-6)
    np.testing.assert_allclose(y_up, np.tile([0.1, 0.2, 1.5], (8, 1)), atol=1e-6)


def test_position_csv_cm_60hz(tmp_path, skeleton):
    rows = [f"{k},{k / 60!r},{k},150,{-k}" for k in range(20)]
    _write(tmp_path, "face.csv", "frame,time_s,Mouth_Lend_x_cm,Mouth_Lend_y_cm,Mouth_Lend_z_cm\n"
           + "\n".join(rows) + "\n")
    cs = _parse(HEAD + '[[position]]\njoint = "Head"\nstart = 100\nend = 109\n'
                       'csv = "face.csv"\nmarker = "Mouth_Lend"\n', skeleton, tmp_path)
    p = cs.positions[0]
    k = 2.0 * np.arange(10)                      # 60 -> 30 Hz: every other file frame
    np.testing.assert_array_equal(p.frames, np.arange(100, 110))
    np.testing.assert_allclose(p.targets_world_m,
                               np.stack([k / 100, np.full(10, 1.5), -k / 100], axis=-1),
                               atol=1e-9)


def test_position_from_bvh_forward_kinematics_resampled(tmp_path, take, skeleton):
    # The take's frames claimed to be at 60 Hz: at 30 Hz motion frame k is file frame 2k.
    _cut_bvh(tmp_path / "fast.bvh", range(150), frame_time_s=1 / 60)
    cs = _parse(HEAD + '[[position]]\njoint = "LeftHand"\noffset = [0.05, 0, 0]\n'
                       'start = 20\nend = 59\nbvh = "fast.bvh"\nsource_start = 10\n'
                       '[[position]]\njoint = "RightFoot"\nsource_joint = "LeftFoot"\n'
                       'start = 0\nend = 3\nbvh = "fast.bvh"\n',
                skeleton, tmp_path)
    hand, foot = cs.positions
    np.testing.assert_array_equal(hand.frames, np.arange(20, 60))
    expected = _world_points(take, "LeftHand", (0.05, 0, 0))[10 + 2 * np.arange(40)]
    np.testing.assert_allclose(hand.targets_world_m, expected, atol=1e-9)
    np.testing.assert_equal(foot.joint, skeleton.index("RightFoot"))
    np.testing.assert_allclose(foot.targets_world_m,
                               _world_points(take, "LeftFoot")[[0, 2, 4, 6]], atol=1e-9)


def test_orientation_quat_rotvec_and_rows(tmp_path, skeleton):
    s = float(np.sqrt(0.5))
    cs = _parse(HEAD + f'[[orientation]]\njoint = "Head"\nframe = 30\n'
                       f'quat_wxyz = [{s!r}, 0, {s!r}, 0]\n'
                       '[[orientation]]\njoint = "Head"\nframes = [1, 2]\n'
                       'rotvec_deg = [[0, 0, 90], [0, 0, -90]]\n'
                       '[[orientation]]\njoint = "Hips"\nframes = [4]\nquat_wxyz = [2, 0, 0, 0]\n',
                skeleton, tmp_path)
    q, r, unit = cs.orientations
    assert isinstance(q, BoneOrientation)
    np.testing.assert_equal(q.joint, skeleton.index("Head"))
    np.testing.assert_allclose(q.rot_world[0], [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(r.rot_world[0], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(r.rot_world[1], [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(unit.rot_world[0], np.eye(3), atol=1e-12)   # normalised
    np.testing.assert_equal(q.weight, DEFAULT_WEIGHTS["orientation"])


def test_joint_angle_one_axis_and_default_order(tmp_path, skeleton):
    cs = _parse(HEAD + '[[joint_angle]]\njoint = "LeftLeg"\nframes = [20, 21]\n'
                       'euler_deg = [60]\norder = "x"\n'
                       '[[joint_angle]]\njoint = "LeftLeg"\nframe = 22\n'
                       'euler_deg = [0, 0, 60]\n', skeleton, tmp_path)
    a, b = cs.joint_angles
    assert isinstance(a, PartialPose)
    np.testing.assert_array_equal(a.joints, [skeleton.index("LeftLeg")])
    np.testing.assert_array_equal(a.frames, [20, 21])
    np.testing.assert_allclose(a.rot_local, [[_rx(60)], [_rx(60)]], atol=1e-12)
    np.testing.assert_allclose(b.rot_local[0, 0], _rx(60), atol=1e-12)     # "ZYX" by default
    np.testing.assert_equal(a.weight, DEFAULT_WEIGHTS["joint_angle"])


def test_distance(tmp_path, skeleton):
    cs = _parse(HEAD + '[[distance]]\na = { joint = "LeftHand", offset = [0, 0, 0.1] }\n'
                       'b = { joint = "RightHand" }\nframes = [50]\ndistance = 0.4\n'
                       '[[distance]]\na = { joint = "Head" }\nb = { joint = "Hips" }\n'
                       'start = 1\nend = 3\ndistances = [0.5, 0.6, 0.7]\n', skeleton, tmp_path)
    d, e = cs.distances
    assert isinstance(d, Distance)
    np.testing.assert_equal((d.joint_a, d.joint_b), (skeleton.index("LeftHand"),
                                                     skeleton.index("RightHand")))
    np.testing.assert_array_equal(d.offset_a_m, [0, 0, 0.1])
    np.testing.assert_array_equal(d.offset_b_m, [0, 0, 0])
    np.testing.assert_array_equal(d.distances_m, [0.4])
    np.testing.assert_array_equal(e.frames, [1, 2, 3])
    np.testing.assert_array_equal(e.distances_m, [0.5, 0.6, 0.7])


def test_projection_and_camera(tmp_path, skeleton):
    cs = _parse(HEAD + '[cameras.front]\nmatrix = [[1000, 0, 640], [0, 900, 360], [0, 0, 1]]\n'
                       'rotation = [3.141592653589793, 0, 0]\ntranslation = [0, 1, 5]\n'
                       '[cameras.side]\nmatrix = [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\n'
                       'rotation = [0, 0, 0]\ntranslation = [0, 0, 3]\n'
                       '[[projection]]\njoint = "Head"\noffset = [0, 0.1, 0]\ncamera = "front"\n'
                       'frames = [30, 31]\npixels = [[646.3, 282.7], [650, 280]]\n'
                       '[[projection]]\njoint = "Hips"\ncamera = "side"\nframe = 2\n'
                       'pixel = [1, 2]\n', skeleton, tmp_path)
    p, q = cs.projections
    assert isinstance(p, Projection)
    np.testing.assert_equal(p.joint, skeleton.index("Head"))
    np.testing.assert_array_equal(p.offset_m, [0, 0.1, 0])
    np.testing.assert_array_equal(p.camera.intrinsics, [[1000, 0, 640], [0, 900, 360],
                                                        [0, 0, 1]])
    np.testing.assert_allclose(p.camera.world2cam_rot, np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    np.testing.assert_array_equal(p.camera.world2cam_t_m, [0, 1, 5])
    np.testing.assert_array_equal(p.pixels, [[646.3, 282.7], [650, 280]])
    np.testing.assert_allclose(q.camera.world2cam_rot, np.eye(3))
    np.testing.assert_array_equal(q.pixels, [[1, 2]])
    np.testing.assert_equal(p.weight, DEFAULT_WEIGHTS["projection"])


def test_contact_offset_ground_weight(tmp_path, skeleton):
    cs = _parse(HEAD + '[[contact]]\njoint = "RightToeBase"\noffset = [0, 0, 0.05]\n'
                       'start = 0\nend = 119\nground = -0.02\nweight = 3\n', skeleton, tmp_path)
    c = cs.contacts[0]
    np.testing.assert_equal((c.joint, c.start, c.end, c.ground_height_m, c.weight),
                            (skeleton.index("RightToeBase"), 0, 119, -0.02, 3.0))
    np.testing.assert_array_equal(c.offset_m, [0, 0, 0.05])


def test_retarget_source_start_and_resampling(tmp_path, take, skeleton):
    cs = _parse('frames = 100\nfps = 30\n[retarget]\nbvh = "cmu_05_01.bvh"\nsource_start = 50\n'
                'weight = 2\n', skeleton, Path(TAKE).parent)
    np.testing.assert_allclose(cs.retarget.rot_local, take.rot_local[50:150], atol=1e-12)
    np.testing.assert_equal(cs.retarget.weight, 2.0)
    _cut_bvh(tmp_path / "fast.bvh", range(150), frame_time_s=1 / 60)
    cs = _parse('frames = 75\nfps = 30\n[retarget]\nbvh = "fast.bvh"\n', skeleton, tmp_path)
    np.testing.assert_allclose(cs.retarget.rot_local, take.rot_local[0:150:2], atol=1e-12)


def test_weights_table_overrides_defaults(tmp_path, skeleton):
    cs = _parse(HEAD + '[weights]\ncontact = 1\njoint_angle = 2.5\n'
                       '[[contact]]\njoint = "LeftFoot"\nstart = 1\nend = 2\n'
                       '[[joint_angle]]\njoint = "LeftLeg"\nframe = 1\nrotvec_deg = [0, 0, 0]\n'
                       '[[joint_angle]]\njoint = "LeftLeg"\nframe = 2\nrotvec_deg = [0, 0, 0]\n'
                       'weight = 9\n', skeleton, tmp_path)
    np.testing.assert_equal([cs.contacts[0].weight, cs.joint_angles[0].weight,
                             cs.joint_angles[1].weight], [1.0, 2.5, 9.0])


def test_keyframes_bvh_may_list_the_joints_in_another_order(tmp_path, take, skeleton):
    # A skeleton listing the same tree in another (still topological) order: the rotations are
    # matched by joint name.
    order = [0] + list(range(11, skeleton.num_joints)) + list(range(1, 11))
    old_to_new = {old: new for new, old in enumerate(order)}
    parents = [-1] + [old_to_new[int(skeleton.parents[old])] for old in order[1:]]
    other = Skeleton(tuple(skeleton.names[o] for o in order), np.array(parents),
                     skeleton.offsets_m[order], skeleton.end_sites_m[order])
    _cut_bvh(tmp_path / "keys.bvh", [3])
    cs = _parse(HEAD + '[keyframes]\nbvh = "keys.bvh"\nframes = [0]\n', other, tmp_path)
    np.testing.assert_allclose(cs.keyframes.rot_local[0], take.rot_local[3][order], atol=1e-12)


def test_relative_paths_resolve_against_the_file_folder(tmp_path, take, skeleton, monkeypatch):
    sub = tmp_path / "sub"
    sub.mkdir()
    _cut_bvh(sub / "keys.bvh", [5])
    _cut_bvh(tmp_path / "keys.bvh", [9])          # a decoy in the current directory
    path = _write(sub, "c.toml", HEAD + '[keyframes]\nbvh = "keys.bvh"\nframes = [0]\n')
    monkeypatch.chdir(tmp_path)
    for cs in (load_constraints(path, skeleton), load_constraints("sub/c.toml", skeleton)):
        np.testing.assert_allclose(cs.keyframes.rot_local[0], take.rot_local[5], atol=1e-12)
    monkeypatch.chdir(sub)
    cs = parse_constraints(path.read_text(), skeleton, tmp_path, "c.toml")
    np.testing.assert_allclose(cs.keyframes.rot_local[0], take.rot_local[9], atol=1e-12)


def test_absolute_paths_are_kept(tmp_path, take, skeleton):
    text = HEAD + f'[keyframes]\nbvh = {str(TAKE)!r}\nframes = [0]\nsource_frames = [7]\n'
    cs = _parse(text.replace("'", '"'), skeleton, tmp_path)
    np.testing.assert_allclose(cs.keyframes.rot_local[0], take.rot_local[7], atol=1e-12)


def test_summary_one_line_per_constraint(tmp_path, skeleton):
    _cut_bvh(tmp_path / "keys.bvh", KEY_SOURCE_FRAMES)
    cs = _parse(ISSUE_EXAMPLE, skeleton, tmp_path)
    lines = constraint_summary(cs, skeleton.names).splitlines()
    np.testing.assert_equal(len(lines), 3)
    assert "120 frames" in lines[0] and "30 fps" in lines[0]
    assert "6 key poses" in lines[1]
    assert "LeftFoot" in lines[2] and "10..25" in lines[2]


# --- bad files --------------------------------------------------------------------------------

@pytest.fixture()
def bad_dir(tmp_path) -> Path:
    """A folder with a 6-frame keys.bvh, a 40-frame 120 Hz C3D (10 frames at 30 Hz) and a
    broken BVH."""
    _cut_bvh(tmp_path / "keys.bvh", KEY_SOURCE_FRAMES)
    xyz = np.tile([[[100.0, 200.0, 1500.0]]], (40, 1, 1))
    raw_c3d_file(tmp_path / "track.c3d", ["LFIN"], xyz)
    _write(tmp_path, "broken.bvh", "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n}\n")
    return tmp_path


KEYS = '[keyframes]\nbvh = "keys.bvh"\n'
CONTACT = '[[contact]]\njoint = "LeftFoot"\nstart = 1\nend = 2\n'
POS = '[[position]]\njoint = "Head"\n'
ORI = '[[orientation]]\njoint = "Head"\nframe = 1\n'
CAM = ('[cameras.front]\nmatrix = [[1000, 0, 640], [0, 1000, 360], [0, 0, 1]]\n'
       'rotation = [0, 0, 0]\ntranslation = [0, 0, 3]\n')

BAD = [
    # (id, text, substrings of the message, TOML line or None)
    ("unknown joint", HEAD + CONTACT.replace("LeftFoot", "LeftFot"),
     ["[[contact]] #1: unknown joint 'LeftFot'; this skeleton has: Hips, "], None),
    ("second table named", HEAD + CONTACT + CONTACT.replace("LeftFoot", "LeftFot"),
     ["[[contact]] #2: unknown joint 'LeftFot'"], None),
    ("keyframe outside", HEAD + KEYS + "frames = [0, 130]\n",
     ["[keyframes]: frame 130 is outside 0..119"], None),
    ("negative frame", HEAD + ORI.replace("frame = 1", "frame = -1") + "rotvec_deg = [0,0,0]\n",
     ["[[orientation]] #1: frame -1 is outside 0..119"], None),
    ("contact end outside", HEAD + CONTACT.replace("end = 2", "end = 120"),
     ["end 120 is outside 0..119"], None),
    ("end before start", HEAD + CONTACT.replace("start = 1", "start = 10"),
     ["end 2 is before start 10"], None),
    ("missing bvh", HEAD + KEYS.replace("keys", "nope") + "frames = [0]\n",
     ["[keyframes]: bvh 'nope.bvh'", "nope.bvh: no such file"], None),
    ("missing c3d", HEAD + POS + 'start = 0\nend = 3\nc3d = "nope.c3d"\nmarker = "LFIN"\n',
     ["[[position]] #1: c3d 'nope.c3d'", "nope.c3d: no such file"], None),
    ("missing csv", HEAD + POS + 'start = 0\nend = 3\ncsv = "nope.csv"\nmarker = "M"\n',
     ["csv 'nope.csv'", "no such file"], None),
    ("broken bvh", HEAD + KEYS.replace("keys", "broken") + "frames = [0]\n",
     ["[keyframes]: bvh 'broken.bvh'", "broken.bvh:line 4"], None),
    ("retarget bvh missing", HEAD + '[retarget]\nbvh = "gone.bvh"\n',
     ["[retarget]: bvh 'gone.bvh'", "no such file"], None),
    ("frames vs source_frames", HEAD + KEYS + "frames = [0, 1, 2]\nsource_frames = [0, 1]\n",
     ["[keyframes]: source_frames has 2 entries but frames has 3"], None),
    ("more keys than file frames", HEAD + KEYS + "frames = [0, 1, 2, 3, 4, 5, 6]\n",
     ["'keys.bvh' has 6 frames but 7 are needed"], None),
    ("source frame outside file", HEAD + KEYS + "frames = [0]\nsource_frames = [6]\n",
     ["source_frames 6 is outside 0..5"], None),
    ("targets rows", HEAD + POS + "frames = [1, 2, 3]\ntargets = [[0, 0, 0], [1, 1, 1]]\n",
     ["targets has 2 rows but 3 frames"], None),
    ("target size", HEAD + POS + "frame = 1\ntarget = [0, 0]\n",
     ["target must be a list of 3 numbers, got [0, 0]"], None),
    ("range longer than track", HEAD + POS + 'start = 0\nend = 50\nc3d = "track.c3d"\n'
     'marker = "LFIN"\n', ["'track.c3d' marker 'LFIN' has 10 frames", "51 are needed"], None),
    ("source_start past track", HEAD + POS + 'start = 0\nend = 1\nc3d = "track.c3d"\n'
     'marker = "LFIN"\nsource_start = 40\n', ["has 0 frames from source frame 40"], None),
    ("retarget too short", HEAD + '[retarget]\nbvh = "keys.bvh"\n',
     ["[retarget]: bvh 'keys.bvh' has 6 frames from source frame 0", "120 are needed"], None),
    ("no marker", HEAD + POS + 'start = 0\nend = 1\nc3d = "track.c3d"\nmarker = "RFIN"\n',
     ["has no marker 'RFIN'; it has: LFIN"], None),
    ("marker missing", HEAD + POS + 'start = 0\nend = 1\nc3d = "track.c3d"\n',
     ["marker is required"], None),
    ("track needs range", HEAD + POS + 'frames = [1]\nc3d = "track.c3d"\nmarker = "LFIN"\n',
     ["covers a range of frames: give start and end"], None),
    ("bad up", HEAD + POS + 'start = 0\nend = 1\nc3d = "track.c3d"\nmarker = "LFIN"\n'
     'up = "x"\n', ["up must be \"y\" or \"z\""], None),
    ("source_joint with targets", HEAD + POS + 'frame = 1\ntarget = [0, 0, 0]\n'
     'source_joint = "Head"\n', ["source_joint applies to bvh only"], None),
    ("two target forms", HEAD + POS + 'frame = 1\ntarget = [0, 0, 0]\ntargets = [[0, 0, 0]]\n',
     ["both target and targets"], None),
    ("no target", HEAD + POS + 'frame = 1\n', ["no target: give exactly one of"], None),
    ("bvh point joint absent", HEAD + POS + 'start = 0\nend = 1\nbvh = "keys.bvh"\n'
     'source_joint = "Nose"\n', ["'keys.bvh' has no joint 'Nose'"], None),
    ("unknown key", HEAD + CONTACT + "strat = 3\n",
     ["[[contact]] #1: unknown key 'strat'", "did you mean 'start'?", "allowed keys: joint"],
     None),
    ("unknown top-level table", HEAD + CONTACT.replace("[[contact]]", "[[contacts]]"),
     ["unknown key 'contacts' at the top level (did you mean 'contact'?)"], None),
    ("unknown key in inline table", HEAD + '[[distance]]\na = { joint = "Head", ofset = [0, 0, '
     '0] }\nb = { joint = "Hips" }\nframe = 1\ndistance = 1\n',
     ["[[distance]] #1: a: unknown key 'ofset'"], None),
    ("unknown weight kind", HEAD + "[weights]\npostion = 3\n",
     ["[weights]: unknown key 'postion' in this table (did you mean 'position'?)"], None),
    ("unknown camera key", HEAD + CAM + "skew = 0\n", ["[cameras.front]: unknown key 'skew'"],
     None),
    ("unknown key in keyframes", HEAD + KEYS + "frames = [0]\nsource_frame = [0]\n",
     ["[keyframes]: unknown key 'source_frame'"], None),
    ("frames a string", 'frames = "120"\nfps = 30\n',
     ["frames must be an integer, got the string '120'"], None),
    ("frames zero", 'frames = 0\nfps = 30\n', ["frames must be 1 .. "], None),
    ("frames huge", f'frames = {10**30}\nfps = 30\n', ["frames must be 1 .. "], None),
    ("frames missing", 'fps = 30\n', ["frames is required"], None),
    ("fps missing", 'frames = 3\n', ["fps is required"], None),
    ("fps bool", 'frames = 3\nfps = true\n', ["fps must be a number, got true"], None),
    ("fps negative", 'frames = 3\nfps = -30\n', ["fps must be positive"], None),
    ("fps nan", 'frames = 3\nfps = nan\n', ["fps must be a finite number"], None),
    ("joint a number", HEAD + CONTACT.replace('"LeftFoot"', "3"),
     ["joint must be a non-empty string, got 3"], None),
    ("offset short", HEAD + CONTACT + "offset = [0, 0]\n",
     ["offset must be a list of 3 numbers"], None),
    ("robust a string", HEAD + POS + 'frame = 1\ntarget = [0, 0, 0]\nrobust = "yes"\n',
     ["robust must be true or false"], None),
    ("frame a float", HEAD + ORI.replace("frame = 1", "frame = 1.5") + "rotvec_deg = [0,0,0]\n",
     ["frame must be an integer, got 1.5"], None),
    ("weight negative", HEAD + CONTACT + "weight = -1\n", ["weight must be positive"], None),
    ("weights zero", HEAD + "[weights]\nposition = 0\n", ["[weights]: position must be "
                                                          "positive"], None),
    ("euler a string", HEAD + ORI + 'euler_deg = "90"\n',
     ["euler_deg must be a list of 3 numbers, got the string '90'"], None),
    ("target infinite", HEAD + POS + "frame = 1\ntarget = [0, inf, 0]\n",
     ["each value of target must be a finite number, got inf"], None),
    ("contact not array", HEAD + "contact = 5\n",
     ["contact must be written as [[contact]] tables"], None),
    ("keyframes not table", HEAD + "keyframes = [1]\n", ["keyframes must be a table"], None),
    ("cameras not tables", HEAD + "[cameras]\nfront = 3\n",
     ["[cameras]: 'front' must be a camera table"], None),
    ("frame and frames", HEAD + ORI + "frames = [2]\nrotvec_deg = [0, 0, 0]\n",
     ["both frame and frames"], None),
    ("no frames", HEAD + '[[orientation]]\njoint = "Head"\nrotvec_deg = [0, 0, 0]\n',
     ["no frames: give exactly one of"], None),
    ("start without end", HEAD + '[[orientation]]\njoint = "Head"\nstart = 3\n'
     'rotvec_deg = [0, 0, 0]\n', ["end is required"], None),
    ("duplicate frames", HEAD + '[[orientation]]\njoint = "Head"\nframes = [3, 4, 3]\n'
     'rotvec_deg = [0, 0, 0]\n', ["frames lists frame 3 twice"], None),
    ("two rotations", HEAD + ORI + "rotvec_deg = [0, 0, 0]\nquat_wxyz = [1, 0, 0, 0]\n",
     ["both quat_wxyz and rotvec_deg"], None),
    ("no rotation", HEAD + ORI, ["no rotation: give exactly one of"], None),
    ("bad order", HEAD + ORI + 'euler_deg = [0, 0, 0]\norder = "ZYQ"\n',
     ["order must be one to three of the letters X, Y, Z"], None),
    ("order with quat", HEAD + ORI + 'quat_wxyz = [1, 0, 0, 0]\norder = "ZYX"\n',
     ["order applies to euler_deg only"], None),
    ("euler length vs order", HEAD + ORI + 'euler_deg = [0, 0, 60]\norder = "X"\n',
     ["euler_deg must be a list of 1 number, got [0, 0, 60]"], None),
    ("zero quaternion", HEAD + ORI + 'quat_wxyz = [0, 0, 0, 0]\n',
     ["quat_wxyz must be a non-zero quaternion"], None),
    ("rotation rows vs frames", HEAD + ORI + 'rotvec_deg = [[0, 0, 0], [0, 0, 1]]\n',
     ["rotvec_deg has 2 rows but there is 1 frame"], None),
    ("pose rows vs joints", HEAD + '[[pose]]\nframe = 1\njoints = ["Head", "Neck"]\n'
     'euler_deg = [[0, 0, 0]]\n', ["euler_deg has 1 row but there are 2 joints"], None),
    ("pose joint twice", HEAD + '[[pose]]\nframe = 1\njoints = ["Head", "Head"]\n'
     'euler_deg = [0, 0, 0]\n', ["joints lists 'Head' twice"], None),
    ("pose unknown joint", HEAD + '[[pose]]\nframe = 1\njoints = ["Head", "Nek"]\n'
     'euler_deg = [0, 0, 0]\n', ["[[pose]] #1: unknown joint 'Nek'"], None),
    ("pose bvh and euler", HEAD + '[[pose]]\nframe = 1\njoints = ["Head"]\nbvh = "keys.bvh"\n'
     'euler_deg = [0, 0, 0]\n', ["give either bvh or euler_deg, not both"], None),
    ("pose no rotations", HEAD + '[[pose]]\nframe = 1\njoints = ["Head"]\n',
     ["give the rotations"], None),
    ("unknown camera", HEAD + CAM + '[[projection]]\njoint = "Head"\ncamera = "back"\n'
     'frame = 1\npixel = [0, 0]\n', ["unknown camera 'back'; this file defines: front"], None),
    ("camera matrix row", HEAD + CAM.replace("[0, 0, 1]]", "[0, 0, 2]]"),
     ["matrix must have the last row [0, 0, 1]"], None),
    ("camera missing translation", HEAD + CAM.replace("translation = [0, 0, 3]\n", ""),
     ["[cameras.front]: translation is required"], None),
    ("pixels rows", HEAD + CAM + '[[projection]]\njoint = "Head"\ncamera = "front"\n'
     'frames = [1, 2]\npixels = [[0, 0]]\n', ["pixels has 1 row but 2 frames"], None),
    ("negative distance", HEAD + '[[distance]]\na = { joint = "Head" }\nb = { joint = "Hips" }'
     '\nframe = 1\ndistance = -0.1\n', ["a distance must be >= 0"], None),
    ("distances count", HEAD + '[[distance]]\na = { joint = "Head" }\nb = { joint = "Hips" }'
     '\nframes = [1, 2]\ndistances = [0.1]\n', ["distances must be a list of 2 numbers"], None),
    ("distance point not table", HEAD + '[[distance]]\na = "Head"\nb = { joint = "Hips" }'
     '\nframe = 1\ndistance = 1\n', ["a must be an inline table"], None),
    ("syntax: unclosed table", HEAD + '[[contact]\njoint = "LeftFoot"\n',
     ["invalid TOML", "column"], 3),
    ("syntax: missing value", 'frames = 120\nfps =\n', ["invalid TOML"], 2),
    ("syntax: duplicate key", 'frames = 120\nfps = 30\nframes = 3\n', ["invalid TOML"], 3),
    ("syntax: at end", 'frames = 120\nfps = 30\nweird = [1,\n', ["invalid TOML"], 4),
    ("syntax: huge integer", 'frames = 120\n\nfps = ' + "9" * 5000 + "\n",
     ["invalid TOML: a number with too many digits"], 3),
    ("syntax: deep nesting", 'frames = 1\nfps = 1\nx = ' + "[" * 3000 + "]" * 3000 + "\n",
     ["invalid TOML"], None),
]


@pytest.mark.parametrize("text, expected, line", [case[1:] for case in BAD],
                         ids=[case[0] for case in BAD])
def test_bad_files_give_one_input_error(bad_dir, skeleton, text, expected, line):
    path = _write(bad_dir, "c.toml", text)
    with pytest.raises(InputError) as info:
        load_constraints(path, skeleton)
    exc = info.value
    assert type(exc) is InputError
    message = str(exc)
    assert exc.source == str(path)
    assert message.startswith(str(path) + (f":line {line}: " if line else ": "))
    for part in expected:
        assert part in message
    np.testing.assert_equal(exc.line, line)


def test_bvh_with_other_joints_or_parents(bad_dir, skeleton):
    renamed = Skeleton(tuple("Skull" if n == "Head" else n for n in skeleton.names),
                       skeleton.parents, skeleton.offsets_m, skeleton.end_sites_m)
    text = HEAD + KEYS + "frames = [0]\n"
    with pytest.raises(InputError, match=r"c.toml: \[keyframes\]: bvh 'keys.bvh' does not have "
                                         r"this skeleton's joints: it lacks Skull; it has joints "
                                         r"the skeleton does not: Head"):
        _parse(text, renamed, bad_dir)
    parents = skeleton.parents.copy()
    parents[skeleton.index("Head")] = skeleton.index("Neck")
    reparented = Skeleton(skeleton.names, parents, skeleton.offsets_m, skeleton.end_sites_m)
    message = r"joint 'Head' has parent 'Neck1' there but 'Neck' in the skeleton"
    with pytest.raises(InputError, match=message):
        _parse(text, reparented, bad_dir)
    with pytest.raises(InputError, match=message):
        _parse(HEAD + '[retarget]\nbvh = "keys.bvh"\n', reparented, bad_dir)
    with pytest.raises(InputError, match=r"\[\[pose\]\] #1: .*" + message):
        _parse(HEAD + '[[pose]]\nframe = 0\njoints = ["Head"]\nbvh = "keys.bvh"\n',
               reparented, bad_dir)


def test_unreadable_constraint_files(tmp_path, skeleton):
    with pytest.raises(InputError, match="no such file"):
        load_constraints(tmp_path / "none.toml", skeleton)
    with pytest.raises(InputError, match="is a directory"):
        load_constraints(tmp_path, skeleton)
    path = tmp_path / "latin1.toml"
    path.write_bytes(b"frames = 120\nfps = 30\n# caf\xe9\n")
    with pytest.raises(InputError, match="not UTF-8") as info:
        load_constraints(path, skeleton)
    np.testing.assert_equal(info.value.line, 3)
    path.write_bytes(b"\xef\xbb\xbfframes = 12\nfps = 30\n")     # a BOM is fine
    np.testing.assert_equal(load_constraints(path, skeleton).num_frames, 12)


def test_max_frames_is_accepted(tmp_path, skeleton):
    cs = _parse(f"frames = {MAX_FRAMES}\nfps = 30\n", skeleton, tmp_path)
    np.testing.assert_equal(cs.num_frames, MAX_FRAMES)


# --- fuzz: random mutations of a valid file give a ConstraintSet or one InputError -----------

FUZZ_BASE = """\
frames = 40
fps = 30

[weights]
position = 1e3

[keyframes]
bvh = "keys.bvh"
frames = [0, 20, 39]
source_frames = [0, 3, 5]

[[pose]]
frames = [10]
joints = ["LeftArm", "LeftForeArm"]
euler_deg = [[0, 0, 30], [0, 0, 45]]
order = "ZYX"

[[position]]
joint = "LeftHand"
offset = [0.0, 0.0, 0.0]
frame = 12
target = [0.3, 1.2, 0.5]

[[position]]
joint = "Head"
start = 2
end = 8
c3d = "track.c3d"
marker = "LFIN"
source_start = 4
robust = true

[[position]]
joint = "Hips"
start = 0
end = 4
csv = "track.csv"
marker = "M"

[[position]]
joint = "RightHand"
start = 0
end = 5
bvh = "keys.bvh"

[[orientation]]
joint = "Head"
frames = [30, 31]
quat_wxyz = [1, 0, 0, 0]

[[joint_angle]]
joint = "LeftLeg"
frame = 20
euler_deg = [60]
order = "X"

[[distance]]
a = { joint = "LeftHand", offset = [0, 0, 0] }
b = { joint = "RightHand" }
frame = 25
distance = 0.4

[cameras.front]
matrix = [[1000, 0, 640], [0, 1000, 360], [0, 0, 1]]
rotation = [0.1, 0.2, 0.3]
translation = [0, 1, 4]

[[projection]]
joint = "Head"
camera = "front"
frames = [5, 6]
pixels = [[600, 300], [610, 305]]

[[contact]]
joint = "LeftFoot"
start = 10
end = 25
ground = 0.0

[retarget]
bvh = "long.bvh"
weight = 1.0
"""

_SNIPPETS = st.sampled_from([
    '"', "'", "[", "]", "[[", "]]", "{", "}", "=", ",", ".", "#", "\n", " ", "-", "-1", "0",
    "1e400", "nan", "inf", "true", "1.5", '"x"', "[]", "[[0, 0, 0]]", "[1, 2]",
    "99999999999999999999999", "1979-05-27", "{}", "{ joint = 1 }", '"LeftFot"',
    "frames = 7\n", "[[position]]\n", "start = 3\n", "end = 100\n", "[keyframes]\n",
    "weight = 0\n", "\nframe = 2", '\nc3d = "track.c3d"', '\nbvh = "keys.bvh"', "\x00",
    "é", "\ud800",
])
_VALUES = st.sampled_from([
    "-1", "0", "1", "2", "39", "40", "1e400", "-inf", "nan", "true", "1.5", '"x"', '""',
    "[]", "[0]", "[0, 0]", "[[0, 0, 0]]", "[1, 2, 3, 4]", "{}", "99999999999999999999999",
    '"LeftFot"', '"Head"', '"keys.bvh"', '"track.c3d"', '"nope.bvh"', '"/"', "1979-05-27",
    "[[1, 2], [3]]", '["Head", 1]', "[true, false, 1]", '"ZYX"', '"Q"', '"z"', '"track.csv"',
])
_VALUE_AT = re.compile(r"= (.*)$", re.MULTILINE)


@st.composite
def _mutated(draw) -> str:
    text = FUZZ_BASE
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["value", "value", "value", "insert", "delete",
                                     "dup_line", "drop_line"]))
        if kind == "value":
            spans = [m.span(1) for m in _VALUE_AT.finditer(text)]
            if not spans:
                continue
            a, b = draw(st.sampled_from(spans))
            text = text[:a] + draw(_VALUES) + text[b:]
            continue
        at = draw(st.integers(0, max(len(text) - 1, 0)))
        if kind == "insert":
            text = text[:at] + draw(_SNIPPETS) + text[at:]
        elif kind == "delete":
            text = text[:at] + text[at + draw(st.integers(1, 12)):]
        else:
            lines = text.split("\n")
            k = draw(st.integers(0, len(lines) - 1))
            lines[k:k + 1] = [lines[k]] * 2 if kind == "dup_line" else []
            text = "\n".join(lines)
    return text


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("fuzz")
    _cut_bvh(folder / "keys.bvh", KEY_SOURCE_FRAMES)
    _cut_bvh(folder / "long.bvh", range(45))
    positions = np.tile([[[0.1, 1.0, 0.2]]], (40, 1, 1))
    positions[8] = np.nan
    write_c3d(folder / "track.c3d", MarkerTrack(("LFIN",), positions, 120.0, "fuzz"))
    rows = [f"{k},{k / 30!r},1,{k},3" for k in range(10)]
    _write(folder, "track.csv", "frame,time_s,M_x_cm,M_y_cm,M_z_cm\n" + "\n".join(rows) + "\n")
    return folder


def test_fuzz_base_is_valid(fuzz_dir, skeleton):
    cs = parse_constraints(FUZZ_BASE, skeleton, fuzz_dir, "fuzz.toml")
    np.testing.assert_equal([len(cs.poses), len(cs.positions), len(cs.orientations),
                             len(cs.joint_angles), len(cs.distances), len(cs.projections),
                             len(cs.contacts)], [1, 4, 1, 1, 1, 1, 1])
    np.testing.assert_equal(np.isnan(cs.positions[1].targets_world_m[:, 0]),
                            [False, True, False, False, False, False, False])  # file frame 8
    np.testing.assert_allclose(cs.positions[2].targets_world_m[:, 1], np.arange(5) / 100)


@settings(max_examples=250, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(text=_mutated())
def test_fuzz_mutations_give_a_constraint_set_or_one_input_error(fuzz_dir, skeleton, text):
    try:
        cs = parse_constraints(text, skeleton, fuzz_dir, "fuzz.toml")
    except InputError as exc:
        assert type(exc) is InputError
        assert str(exc).startswith("fuzz.toml")
        return
    assert isinstance(cs, ConstraintSet)
    constraint_summary(cs, skeleton.names)


def test_every_constraint_table_fills_a_constraint_set_field_and_has_its_reader():
    import dataclasses

    from runtime.offline.constraint_file import BodyConstraintParser
    from runtime.offline.constraint_parser import TABLE_FIELDS
    from runtime.offline.point_constraint_file import PointConstraintParser
    from solver.constraints import ConstraintSet

    fields = {f.name for f in dataclasses.fields(ConstraintSet)} - {"num_frames", "fps"}
    assert {field for field, _ in TABLE_FIELDS.values()} == fields
    assert set(BodyConstraintParser.TABLES) == set(TABLE_FIELDS)
    for parser in (BodyConstraintParser, PointConstraintParser):
        assert set(parser.TABLES) <= set(TABLE_FIELDS)
        for table in parser.TABLES:
            assert callable(getattr(parser, "_" + table)), (parser.__name__, table)
