"""Acclaim ASF/AMC reading and conversion: a hand-worked pair, an independent FK straight from
the Acclaim formula, the shared converted BVHs, every shared AMC, malformed input, and fuzz."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from runtime.formats.asf_amc import (AmcMotion, AsfSkeleton, find_asf_for_amc,
                                     load_asf_amc_motion, motion_from_asf_amc, read_amc,
                                     read_asf, skeleton_from_asf)
from solver.conventions import METRES_PER_CMU_ASF_UNIT
from solver.errors import InputError
from solver.kinematics import forward_kinematics

U = METRES_PER_CMU_ASF_UNIT

# Root -> lhipjoint (no dofs) -> lfoot (dof rz only). CRLF line endings, a latin-1 byte (0xE9)
# in a comment, ( ) and , as whitespace in limits, a :documentation block.
TINY_ASF = (
    "# tiny hand-made skeleton, caf\xe9 (latin-1)\n"
    ":version 1.10\n"
    ":name tiny\n"
    ":units\n"
    "  mass 1.0\n"
    "  length 0.45\n"
    "  angle deg\n"
    ":documentation\n"
    "   made by hand for tests/test_asf_amc.py\n"
    ":root\n"
    "   order TX TY TZ RX RY RZ\n"
    "   axis XYZ\n"
    "   position 0 0 0\n"
    "   orientation 0 0 0\n"
    ":bonedata\n"
    "  begin\n"
    "     id 1\n"
    "     name lhipjoint\n"
    "     direction 1 0 0\n"
    "     length 2\n"
    "     axis 0 0 0  XYZ\n"
    "  end\n"
    "  begin\n"
    "     id 2\n"
    "     name lfoot\n"
    "     direction 0 0 1\n"
    "     length 3\n"
    "     axis 90 0 0  XYZ\n"
    "    dof rz\n"
    "    limits (-180.0, 180.0)\n"
    "  end\n"
    ":hierarchy\n"
    "  begin\n"
    "    root lhipjoint\n"
    "    lhipjoint lfoot\n"
    "  end\n"
).replace("\n", "\r\n")

TINY_AMC = (
    "#!OML:ASF X:\\f\xfcr Bonn\\tiny.ASF\n"
    ":FULLY-SPECIFIED\n"
    ":DEGREES\n"
    "1\n"
    "root 1 2 3 0 0 90\n"
    "lfoot 9.0e+001\n"
    "2\n"
    "root 0 0 0 0 0 0\n"
    "lfoot 6.74781e-016\n"
    "3\n"
    "lfoot 0\n"
    "root 0 0 0 450 0 90\n"
).replace("\n", "\r\n")

# The tiny pair by hand (ASF units; world = Y up). Joints: Hips (root), LHipJoint at the start
# of lhipjoint (= the root), LeftFoot at the start of lfoot (= the end of lhipjoint); the end
# site is the tip of lfoot.
#   lfoot: C = Rx(90) (axis 90 0 0 XYZ), M = Rz(rz), so C M C^-1 is a turn by rz about
#   C z = Rx(90) (0,0,1) = (0,-1,0), i.e. Ry(-rz).
# Frame 1: root at (1,2,3), G_root = Rz(90). lhipjoint has no dofs: G = Rz(90), its end is
#   (1,2,3) + Rz(90) (2,0,0) = (1,4,3). lfoot rz = 90: G = Rz(90) Ry(-90);
#   Ry(-90) (0,0,1) = (-1,0,0), Rz(90) (-1,0,0) = (0,-1,0): the tip is (1,4,3) + 3 (0,-1,0).
# Frame 2: all zero (6.7e-16 deg is zero to 1e-17): the rest pose, tip = (2,0,0) + (0,0,3).
# Frame 3 (bone lines in another order; RX = 450 = 90 unwrapped): G_root = Rz(90) Rx(90) (RX
#   applied first). (2,0,0) -> Rx (2,0,0) -> Rz (0,2,0). lfoot rz = 0: (0,0,3) -> Rx (0,-3,0)
#   -> Rz (3,0,0); the tip is (0,2,0) + (3,0,0).
TINY_JOINTS = np.array([
    [[1, 2, 3], [1, 2, 3], [1, 4, 3]],
    [[0, 0, 0], [0, 0, 0], [2, 0, 0]],
    [[0, 0, 0], [0, 0, 0], [0, 2, 0]],
], dtype=float)
TINY_TIPS = np.array([[1, 1, 3], [2, 0, 3], [3, 2, 0]], dtype=float)


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_bytes(text.encode("latin-1"))
    return path


@pytest.fixture()
def tiny(tmp_path):
    return _write(tmp_path, "tiny.asf", TINY_ASF), _write(tmp_path, "tiny_01.amc", TINY_AMC)


def test_tiny_pair_by_hand(tiny):
    asf_path, amc_path = tiny
    asf = read_asf(asf_path)
    assert asf.name == "tiny"
    assert asf.unit_m == pytest.approx(U, rel=1e-15)
    assert asf.root_order == ("TX", "TY", "TZ", "RX", "RY", "RZ")
    assert [b.name for b in asf.bones] == ["lhipjoint", "lfoot"]
    assert [b.parent for b in asf.bones] == ["root", "lhipjoint"]
    assert asf.bones[0].dofs == () and asf.bones[1].dofs == ("rz",)
    np.testing.assert_array_equal(asf.bones[1].axis_deg, [90, 0, 0])

    amc = read_amc(amc_path, asf)
    np.testing.assert_array_equal(amc.frame_numbers, [1, 2, 3])
    assert sorted(amc.values) == ["lfoot", "root"]
    np.testing.assert_array_equal(amc.values["root"][2], [0, 0, 0, 450, 0, 90])
    np.testing.assert_array_equal(amc.values["lfoot"][:, 0], [90, 6.74781e-16, 0])

    motion = motion_from_asf_amc(asf, amc, fps=120.0)
    sk = motion.skeleton
    assert sk.names == ("Hips", "LHipJoint", "LeftFoot")
    np.testing.assert_array_equal(sk.parents, [-1, 0, 1])
    np.testing.assert_allclose(sk.offsets_m, np.array([[0, 0, 0], [0, 0, 0], [2, 0, 0]]) * U,
                               rtol=0, atol=1e-15)
    np.testing.assert_allclose(sk.end_sites_m[2], np.array([0, 0, 3]) * U, rtol=0, atol=1e-15)
    assert np.isnan(sk.end_sites_m[:2]).all()
    assert motion.fps == 120.0 and motion.num_frames == 3

    rot_w, pos_w = forward_kinematics(sk.parents, motion.rot_local, motion.pos_local_m)
    np.testing.assert_allclose(pos_w, TINY_JOINTS * U, rtol=0, atol=1e-12)
    tips = pos_w[:, 2] + np.einsum("tab,b->ta", rot_w[:, 2], sk.end_sites_m[2])
    np.testing.assert_allclose(tips, TINY_TIPS * U, rtol=0, atol=1e-12)


def test_find_and_load_beside_the_amc(tiny, tmp_path):
    asf_path, amc_path = tiny
    assert find_asf_for_amc(amc_path) == asf_path
    motion = load_asf_amc_motion(amc_path)
    assert motion.skeleton.names == ("Hips", "LHipJoint", "LeftFoot")
    lone = _write(tmp_path, "other_01.amc", TINY_AMC)
    with pytest.raises(InputError, match="no ASF"):
        load_asf_amc_motion(lone)
    _write(tmp_path, "tiny_01.asf", TINY_ASF)          # tiny.asf and tiny_01.asf both fit
    with pytest.raises(InputError, match="several ASF"):
        find_asf_for_amc(amc_path)
    np.testing.assert_array_equal(load_asf_amc_motion(amc_path, asf_path).rot_local,
                                  motion.rot_local)


def test_lone_cr_is_a_line_end_or_a_space(tiny, tmp_path):
    asf = read_asf(tiny[0])
    reference = read_amc(tiny[1], asf).values["root"]
    # A lone CR between two lines, and one inside a line.
    as_line_end = TINY_AMC.replace("root 0 0 0 0 0 0\r\n", "root 0 0 0 0 0 0\r")
    as_space = TINY_AMC.replace("root 1 2 3 0 0 90", "root 1 2 3\r0 0 90")
    for i, text in enumerate((as_line_end, as_space)):
        amc = read_amc(_write(tmp_path, f"cr{i}.amc", text), asf)
        np.testing.assert_array_equal(amc.values["root"], reference)


# ---------------------------------------------------------------------------------------------
# Independent FK (scipy, straight from the Acclaim formula) on real files


def _acclaim_fk(asf: AsfSkeleton, amc: AmcMotion, ends: dict | None = None) -> np.ndarray:
    """Bone start positions (T, 1 + bones, 3) in metres by the README formula:
    G = G_parent C M C^-1, start = parent's end, end = start + G direction length. Fills
    ``ends`` (if given) with each bone's end, in metres."""
    def euler(letters, angles_deg):                    # first letter applied first
        return Rotation.from_euler(letters.lower(), angles_deg, degrees=True).as_matrix()

    to_deg = 180.0 / np.pi if (amc.angle_unit or asf.angle_unit) == "rad" else 1.0
    root = amc.values["root"] * np.where([c[0] == "R" for c in asf.root_order], to_deg, 1.0)
    col = {c: i for i, c in enumerate(asf.root_order)}
    rot_letters = "".join(c[1] for c in asf.root_order if c[0] == "R")
    c_root = euler(asf.root_axis_order, asf.root_orientation)
    m_root = euler(rot_letters, root[:, [col["R" + a] for a in rot_letters]])
    glob = {"root": c_root @ m_root @ c_root.T}
    end = {"root": root[:, [col["TX"], col["TY"], col["TZ"]]] + asf.root_position}
    starts = [end["root"]]
    for b in asf.bones:
        c = euler(b.axis_order, b.axis_deg)
        if b.dofs:
            m = euler("".join(d[1] for d in b.dofs), amc.values[b.name] * to_deg)
        else:
            m = np.eye(3)
        glob[b.name] = glob[b.parent] @ c @ m @ c.T
        starts.append(end[b.parent])
        end[b.name] = end[b.parent] + glob[b.name] @ (b.direction * b.length)
    if ends is not None:
        ends.update((name, value * asf.unit_m) for name, value in end.items())
    return np.stack(starts, axis=1) * asf.unit_m


@pytest.mark.parametrize("amc_rel", [
    "walk/cmu_131_09.amc",
    "walk/hdm05_bd_sneak2StepsLStart_001.amc",
])
def test_independent_acclaim_fk(mocap_dir, amc_rel):
    amc_path = mocap_dir / "body/cmu31" / amc_rel
    asf = read_asf(find_asf_for_amc(amc_path))
    amc = read_amc(amc_path, asf)
    motion = motion_from_asf_amc(asf, amc)
    _, pos = forward_kinematics(motion.skeleton.parents, motion.rot_local, motion.pos_local_m)
    np.testing.assert_allclose(pos, _acclaim_fk(asf, amc), rtol=0, atol=1e-9)


def test_radians_give_the_same_motion(tmp_path):
    asf_text = _sub(_sub(TINY_ASF, "angle deg", "angle rad"), "axis 90 0 0",
                    f"axis {float(np.pi / 2)!r} 0 0")
    half_pi, rx = repr(float(np.pi / 2)), repr(float(np.radians(450)))
    amc_text = (f"1\r\nroot 1 2 3 0 0 {half_pi}\r\nlfoot {half_pi}\r\n"
                f"2\r\nroot 0 0 0 0 0 0\r\nlfoot 0\r\n"
                f"3\r\nlfoot 0\r\nroot 0 0 0 {rx} 0 {half_pi}\r\n")
    asf = read_asf(_write(tmp_path, "rad.asf", asf_text))
    assert asf.angle_unit == "rad"
    np.testing.assert_allclose(asf.bones[1].axis_deg, [90, 0, 0], rtol=0, atol=1e-12)
    amc = read_amc(_write(tmp_path, "rad.amc", amc_text), asf)
    assert amc.angle_unit is None
    motion = motion_from_asf_amc(asf, amc)
    rot, pos = forward_kinematics(motion.skeleton.parents, motion.rot_local, motion.pos_local_m)
    np.testing.assert_allclose(pos, TINY_JOINTS * U, rtol=0, atol=1e-12)
    tips = pos[:, 2] + np.einsum("tab,b->ta", rot[:, 2], motion.skeleton.end_sites_m[2])
    np.testing.assert_allclose(tips, TINY_TIPS * U, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pos, _acclaim_fk(asf, amc), rtol=0, atol=1e-12)


def test_general_orders_match_the_acclaim_formula(tmp_path):
    """Root channels in another order, a root orientation in ZYX, a bone axis in ZXY and dofs
    listed rz rx ry: each is applied in the order listed, as the Acclaim spec says."""
    asf_text = _sub(TINY_ASF, "order TX TY TZ RX RY RZ", "order RZ TX rx TY RY tz")
    asf_text = _sub(asf_text, "   axis XYZ", "   axis ZYX")
    asf_text = _sub(asf_text, "orientation 0 0 0", "orientation 10 -20 30")
    asf_text = _sub(asf_text, "position 0 0 0", "position 0.5 1 -2")
    asf_text = _sub(asf_text, "axis 90 0 0  XYZ", "axis 30 -20 90 zxy")
    asf_text = _sub(asf_text, "dof rz", "dof rz rx ry")
    asf_text = _sub(asf_text, "(-180.0, 180.0)", "(-180 180) (-180 180)\r\n (-180 180)")
    asf = read_asf(_write(tmp_path, "orders.asf", asf_text))
    assert asf.root_order == ("RZ", "TX", "RX", "TY", "RY", "TZ")
    assert asf.bones[1].dofs == ("rz", "rx", "ry") and asf.bones[1].axis_order == "ZXY"
    rng = np.random.default_rng(7)
    def numbers(n):
        return " ".join(repr(float(x)) for x in rng.uniform(-200, 200, n))

    frames = "".join(f"{i + 1}\r\nroot {numbers(6)}\r\nlfoot {numbers(3)}\r\n"
                     for i in range(20))
    amc = read_amc(_write(tmp_path, "orders.amc", ":DEGREES\r\n" + frames), asf)
    motion = motion_from_asf_amc(asf, amc)
    rot, pos = forward_kinematics(motion.skeleton.parents, motion.rot_local, motion.pos_local_m)
    ends: dict = {}
    np.testing.assert_allclose(pos, _acclaim_fk(asf, amc, ends), rtol=0, atol=1e-12)
    # The leaf's end site is the tip of lfoot.
    tip = pos[:, 2] + np.einsum("tab,b->ta", rot[:, 2], motion.skeleton.end_sites_m[2])
    np.testing.assert_allclose(tip, ends["lfoot"], rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# The shared converted BVHs

BVH_CASES = [
    "walk/cmu_131_09.amc",
    "walk/cmu_05_01.amc",
    "balance/cmu_49_19.amc",
    "walk/hdm05_bd_sneak2StepsLStart_001.amc",
    "run/hdm05_bk_jogLeftCircle4StepsRstart_003.amc",
    "sit/hdm05_dg_squat1Reps_025.amc",
]


@pytest.mark.parametrize("amc_rel", BVH_CASES)
def test_matches_the_shared_bvh(mocap_dir, amc_rel):
    from runtime.formats import bvh
    amc_path = mocap_dir / "body/cmu31" / amc_rel
    motion = load_asf_amc_motion(amc_path)
    ref = bvh.motion_from_bvh(bvh.read_bvh(amc_path.with_suffix(".bvh")), U)
    assert ref.skeleton.names == motion.skeleton.names
    np.testing.assert_array_equal(ref.skeleton.parents, motion.skeleton.parents)
    assert ref.num_frames == motion.num_frames          # BVH frame i = AMC frame i + 1
    _, pos = forward_kinematics(motion.skeleton.parents, motion.rot_local, motion.pos_local_m)
    _, pos_ref = forward_kinematics(ref.skeleton.parents, ref.rot_local, ref.pos_local_m)
    # README: the BVHs agree with an independent FK to 1.1e-4 units (6 um).
    np.testing.assert_allclose(pos, pos_ref, rtol=0, atol=1.2e-4 * U)


def test_bvh_template_and_conversion_match_the_shared_bvh(mocap_dir, tmp_path):
    from runtime.formats import bvh
    from runtime.formats.asf_amc import bvh_from_asf_amc, bvh_template_from_asf

    folder = mocap_dir / "body/cmu31/walk"
    asf = read_asf(folder / "hdm05_bk.asf")
    amc = read_amc(folder / "hdm05_bk_sneak2StepsLStart_004.amc", asf)
    ref = bvh.read_bvh(folder / "hdm05_bk_sneak2StepsLStart_004.bvh")
    template = bvh_template_from_asf(asf)
    assert template.names == ref.names and template.num_frames == 0
    np.testing.assert_array_equal(template.parents, ref.parents)
    assert [j.channels for j in template.joints] == [j.channels for j in ref.joints]
    # The shared BVH writes OFFSETs and End Sites to 5 decimals.
    np.testing.assert_allclose([j.offset for j in template.joints],
                               [j.offset for j in ref.joints], rtol=0, atol=6e-6)
    assert [j.end_site is None for j in template.joints] == [j.end_site is None
                                                             for j in ref.joints]
    np.testing.assert_allclose([j.end_site for j in template.joints if j.end_site is not None],
                               [j.end_site for j in ref.joints if j.end_site is not None],
                               rtol=0, atol=6e-6)
    out = bvh_from_asf_amc(asf, amc)
    assert out.frame_time_s == pytest.approx(1 / 120)
    # Compare rotations, not raw Euler triples (README): FK of a written-and-read file.
    path = tmp_path / "out.bvh"
    bvh.write_bvh(path, out)
    back = bvh.motion_from_bvh(bvh.read_bvh(path), asf.unit_m)
    motion = motion_from_asf_amc(asf, amc)
    _, pos = forward_kinematics(motion.skeleton.parents, motion.rot_local, motion.pos_local_m)
    _, pos_back = forward_kinematics(back.skeleton.parents, back.rot_local, back.pos_local_m)
    np.testing.assert_allclose(pos_back, pos, rtol=0, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# Every shared AMC


def test_every_shared_amc_loads(mocap_dir):
    with open(mocap_dir / "manifest.csv", newline="", encoding="utf-8") as f:
        rows = {r["file"]: r for r in csv.DictReader(f) if r["file"].endswith(".amc")
                and r["file"].startswith("body/cmu31/")}
    paths = sorted((mocap_dir / "body/cmu31").glob("*/*.amc"))
    assert len(paths) == len(rows) > 100
    asfs: dict[Path, AsfSkeleton] = {}
    for path in paths:
        row = rows[path.relative_to(mocap_dir).as_posix()]
        asf_path = find_asf_for_amc(path)
        asf = asfs.get(asf_path) or asfs.setdefault(asf_path, read_asf(asf_path))
        amc = read_amc(path, asf)
        assert amc.num_frames == int(row["frames"]), path
        np.testing.assert_array_equal(amc.frame_numbers, np.arange(1, amc.num_frames + 1))
        assert sum(v.shape[1] for v in amc.values.values()) == int(row["channels"]) == 62
        motion = motion_from_asf_amc(asf, amc)
        assert motion.skeleton.num_joints == 31
        assert np.isfinite(motion.rot_local).all() and np.isfinite(motion.pos_local_m).all()


def test_joint_names_and_order_match_the_shared_bvh(mocap_dir):
    folder = mocap_dir / "body/cmu31/walk"
    names = re.findall(r"(?:ROOT|JOINT)\s+(\S+)",
                       (folder / "cmu_131_09.bvh").read_text(encoding="latin-1"))
    for asf_name in ("cmu_131.asf", "cmu_05.asf", "hdm05_bd.asf"):
        assert skeleton_from_asf(read_asf(folder / asf_name)).names == tuple(names)


# ---------------------------------------------------------------------------------------------
# Malformed input


def _line_of(text: str, needle: str) -> int:
    """1-based line of the only line containing needle."""
    hits = [i for i, line in enumerate(text.replace("\r\n", "\n").split("\n"), 1)
            if needle in line]
    assert len(hits) == 1, f"{needle!r} is on lines {hits}"
    return hits[0]


def _eof(text: str) -> int:
    """1-based number of the last line."""
    return len(text.replace("\r\n", "\n").rstrip("\n").split("\n"))


def _sub(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


_ASF_EOF = _eof(TINY_ASF)
ASF_CASES = [
    # (id, text, line, message regex)
    ("empty", "", 1, "no :root"),
    ("no-root", re.sub(r":root\r\n(.*\r\n){4}", "", TINY_ASF), _ASF_EOF - 5, "no :root"),
    ("root-no-order", _sub(TINY_ASF, "   order TX TY TZ RX RY RZ\r\n", ""),
     _line_of(TINY_ASF, ":root"), "no 'order'"),
    ("root-order", _sub(TINY_ASF, "order TX TY TZ RX RY RZ", "order TX TY RX RY RZ"),
     _line_of(TINY_ASF, "order TX"), "order"),
    ("truncated-in-bone", TINY_ASF[:TINY_ASF.index("    dof rz")],
     _line_of(TINY_ASF, "dof rz") - 1,
     "no 'end'"),
    ("direction-nan", _sub(TINY_ASF, "direction 0 0 1", "direction 0 0 x1"),
     _line_of(TINY_ASF, "direction 0 0 1"), "expected a number"),
    ("direction-2", _sub(TINY_ASF, "direction 0 0 1", "direction 0 1"),
     _line_of(TINY_ASF, "direction 0 0 1"), "expected 3 numbers"),
    ("direction-zero", _sub(TINY_ASF, "direction 0 0 1", "direction 0 0 0"),
     _line_of(TINY_ASF, "direction 0 0 1"), "non-zero"),
    ("length-inf", _sub(TINY_ASF, "length 3", "length inf"), _line_of(TINY_ASF, "length 3"),
     "expected a number"),
    ("axis-order", _sub(TINY_ASF, "axis 90 0 0  XYZ", "axis 90 0 0  XYQ"),
     _line_of(TINY_ASF, "axis 90"), "axis order"),
    ("dof", _sub(TINY_ASF, "dof rz", "dof rz tx"), _line_of(TINY_ASF, "dof rz"), "dof"),
    ("limits-count", _sub(TINY_ASF, "(-180.0, 180.0)", "(-180.0 180.0)\r\n   (-1 1)"),
     _line_of(TINY_ASF, "limits"), "limit values"),
    ("unknown-entry", _sub(TINY_ASF, "     length 3", "     lenght 3"),
     _line_of(TINY_ASF, "length 3"), "unknown entry"),
    ("no-length", _sub(TINY_ASF, "     length 3\r\n", ""), _line_of(TINY_ASF, "id 2") - 1,
     "no 'length'"),
    ("duplicate-bone", _sub(TINY_ASF, "name lfoot", "name lhipjoint"),
     _line_of(TINY_ASF, "id 2") - 1, "duplicate bone"),
    ("hierarchy-unknown", _sub(TINY_ASF, "lhipjoint lfoot", "lhipjoint lfot"),
     _line_of(TINY_ASF, "lhipjoint lfoot"), "unknown bone 'lfot'"),
    ("not-connected", _sub(TINY_ASF, "    lhipjoint lfoot\r\n", ""),
     _line_of(TINY_ASF, "id 2") - 1, "not connected"),
    ("second-parent", _sub(TINY_ASF, "root lhipjoint", "root lhipjoint lfoot"),
     _line_of(TINY_ASF, "lhipjoint lfoot"), "second parent"),
    ("no-hierarchy", TINY_ASF[:TINY_ASF.index(":hierarchy")],
     _line_of(TINY_ASF, ":hierarchy") - 1,
     "no :hierarchy"),
    ("hierarchy-no-end", TINY_ASF[:TINY_ASF.rindex("  end")], _ASF_EOF - 1, "no 'end'"),
    ("angle-unit", _sub(TINY_ASF, "angle deg", "angle grad"), _line_of(TINY_ASF, "angle deg"),
     "deg or rad"),
    ("length-unit", _sub(TINY_ASF, "length 0.45", "length -0.45"),
     _line_of(TINY_ASF, "length 0.45"), "positive"),
    ("text-before-keyword", "hello\r\n" + TINY_ASF, 1, "keyword"),
    ("second-root", _sub(TINY_ASF, ":bonedata\r\n", ":root\r\n:bonedata\r\n"),
     _line_of(TINY_ASF, ":bonedata"),
     rf"second :root \(the first is at line {_line_of(TINY_ASF, ':root')}\)"),
    ("second-hierarchy", TINY_ASF + ":hierarchy\r\n", _ASF_EOF + 1,
     rf"second :hierarchy \(the first is at line {_line_of(TINY_ASF, ':hierarchy')}\)"),
]


@pytest.mark.parametrize("text, line, message", [c[1:] for c in ASF_CASES],
                         ids=[c[0] for c in ASF_CASES])
def test_malformed_asf(tmp_path, text, line, message):
    path = _write(tmp_path, "bad.asf", text)
    with pytest.raises(InputError, match=message) as info:
        read_asf(path)
    assert info.value.line == line
    assert info.value.source == str(path)
    assert str(info.value).startswith(f"{path}:line {line}: ")


_AMC_EOF = _eof(TINY_AMC)
AMC_CASES = [
    ("empty", "", 1, "no frames"),
    ("header-only", TINY_AMC[:TINY_AMC.index("1\r\n")], _line_of(TINY_AMC, ":DEGREES"),
     "no frames"),
    ("too-few", _sub(TINY_AMC, "root 1 2 3 0 0 90", "root 1 2 3 0 0"),
     _line_of(TINY_AMC, "root 1 2 3"), "expected 6 values, got 5"),
    ("too-many", _sub(TINY_AMC, "lfoot 9.0e+001", "lfoot 9.0e+001 1"),
     _line_of(TINY_AMC, "lfoot 9.0e"), "expected 1 values, got 2"),
    ("not-a-number", _sub(TINY_AMC, "root 0 0 0 0 0 0", "root 0 0 0 0 zero 0"),
     _line_of(TINY_AMC, "root 0 0 0 0 0 0"), "expected a number, got 'zero'"),
    ("nan", _sub(TINY_AMC, "lfoot 6.74781e-016", "lfoot nan"),
     _line_of(TINY_AMC, "lfoot 6.7"), "expected a number"),
    ("underscore", _sub(TINY_AMC, "lfoot 6.74781e-016", "lfoot 6_7"),
     _line_of(TINY_AMC, "lfoot 6.7"), "expected a number"),
    ("unknown-bone", _sub(TINY_AMC, "lfoot 9.0e+001", "lfemur 9.0e+001"),
     _line_of(TINY_AMC, "lfoot 9.0e"), "unknown bone 'lfemur'"),
    ("dofless-bone-with-values", _sub(TINY_AMC, "lfoot 0\r\n", "lfoot 0\r\nlhipjoint 1\r\n"),
     _line_of(TINY_AMC, "lfoot 0") + 1, "expected 0 values"),
    ("out-of-sequence", _sub(TINY_AMC, "\r\n3\r\n", "\r\n4\r\n"), _line_of(TINY_AMC, "lfoot 0") - 1,
     "out of sequence: expected 3"),
    ("missing-bone", _sub(TINY_AMC, "lfoot 6.74781e-016\r\n", ""),
     _line_of(TINY_AMC, "root 0 0 0 0 0 0") - 1, "frame 2 has no line for lfoot"),
    ("truncated", TINY_AMC[:TINY_AMC.rindex("root")], _line_of(TINY_AMC, "lfoot 0") - 1,
     "frame 3 has no line for root"),
    ("twice", _sub(TINY_AMC, "lfoot 0\r\n", "lfoot 0\r\nlfoot 0\r\n"),
     _line_of(TINY_AMC, "lfoot 0") + 1, "twice"),
    ("before-first-frame", _sub(TINY_AMC, ":DEGREES\r\n", ":DEGREES\r\nroot 1 2 3 4 5 6\r\n"),
     _line_of(TINY_AMC, ":DEGREES") + 1, "before the first frame"),
    ("header-after-frames", TINY_AMC + ":DEGREES\r\n", _AMC_EOF + 1, "after the first frame"),
    ("huge-frame-number", _sub(TINY_AMC, "\r\n1\r\n", "\r\n" + "9" * 30 + "\r\n"),
     _line_of(TINY_AMC, ":DEGREES") + 1, "too large"),
]


@pytest.mark.parametrize("text, line, message", [c[1:] for c in AMC_CASES],
                         ids=[c[0] for c in AMC_CASES])
def test_malformed_amc(tmp_path, text, line, message):
    asf = read_asf(_write(tmp_path, "tiny.asf", TINY_ASF))
    path = _write(tmp_path, "bad.amc", text)
    with pytest.raises(InputError, match=message) as info:
        read_amc(path, asf)
    assert info.value.line == line
    assert str(info.value).startswith(f"{path}:line {line}: ")


def test_unreadable_paths_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="missing.asf: no such file"):
        read_asf(tmp_path / "missing.asf")
    with pytest.raises(InputError, match="is a directory"):
        read_amc(tmp_path, read_asf(_write(tmp_path, "tiny.asf", TINY_ASF)))


# ---------------------------------------------------------------------------------------------
# Fuzz: mutated files raise InputError or parse; nothing else escapes

_ALPHABET = "0123456789 .-+eE\r\n\t#:(),_xyzXYZrtl" + "\xfc\xe9\x00"
_EDIT = st.tuples(st.sampled_from(["delete", "insert", "replace", "truncate", "dup-line",
                                   "drop-line"]),
                  st.floats(0, 1, exclude_max=True), st.text(_ALPHABET, min_size=1, max_size=4))


def _mutate(text: str, edits) -> str:
    for kind, where, chars in edits:
        i = int(where * (len(text) + 1))
        if kind == "delete":
            text = text[:i] + text[i + len(chars):]
        elif kind == "insert":
            text = text[:i] + chars + text[i:]
        elif kind == "replace":
            text = text[:i] + chars + text[i + len(chars):]
        elif kind == "truncate":
            text = text[:i]
        else:
            lines = text.split("\n")
            k = min(int(where * len(lines)), len(lines) - 1)
            lines[k:k + 1] = [lines[k]] * 2 if kind == "dup-line" else []
            text = "\n".join(lines)
    return text


_FUZZ = settings(max_examples=200, deadline=None, database=None)


@_FUZZ
@given(edits=st.lists(_EDIT, min_size=1, max_size=4))
def test_fuzz_asf(tmp_path_factory, edits):
    path = _write(tmp_path_factory.mktemp("fuzz"), "f.asf", _mutate(TINY_ASF, edits))
    try:
        asf = read_asf(path)
    except InputError:
        return
    try:
        skeleton_from_asf(asf)
    except InputError:
        pass


@_FUZZ
@given(edits=st.lists(_EDIT, min_size=1, max_size=4))
def test_fuzz_amc(tmp_path_factory, edits):
    folder = tmp_path_factory.mktemp("fuzz")
    asf = read_asf(_write(folder, "tiny.asf", TINY_ASF))
    path = _write(folder, "f.amc", _mutate(TINY_AMC, edits))
    try:
        amc = read_amc(path, asf)
    except InputError:
        return
    motion = motion_from_asf_amc(asf, amc)
    assert np.isfinite(motion.rot_local).all()


def test_an_asf_skeletons_bone_names_name_its_joints_in_a_marker_set(tiny):
    """A marker set used with an ASF skeleton may name the ASF's bones (``lfoot``) as well as
    the joints' BVH names (``LeftFoot``); a name that is neither is refused, listing both."""
    from runtime.types.marker_set import parse_marker_set

    skeleton = skeleton_from_asf(read_asf(tiny[0]))
    marker_set = parse_marker_set('[markers.HEEL]\njoint = "lfoot"\n'
                                  '[markers.ANKLE]\njoint = "LeftFoot"\n'
                                  '[markers.PELVIS]\njoint = "root"\n', skeleton)
    assert list(marker_set.joints) == [skeleton.index("LeftFoot")] * 2 + [0]
    with pytest.raises(InputError, match="lfemur.*aliases: .*lfoot"):
        parse_marker_set('[markers.KNEE]\njoint = "lfemur"\n', skeleton)
