"""The benchmark-only retargeting of the Bandai Namco walks (`bench.bandai_walks`): its targets
follow the source bones' directions with the CMU skeleton's bone lengths.

No Bandai data is read: the source is a skeleton of the Bandai joint tree built here, with
Bandai-like offsets (bones along local X, cm), in random poses.
"""

from pathlib import Path

import numpy as np

from bench.bandai_walks import (CMU_FROM_BANDAI, CMU_TIPS, polyline_point,
                                direction_targets, world_positions)
from capture.rest_pose_fit import rest_pose
from runtime.skeleton_file import load_skeleton
from solver.kinematics import forward_kinematics
from solver.rotations import matrix_from_rotvec
from solver.skeleton import Motion, Skeleton

REPO = Path(__file__).resolve().parents[1]
CMU = load_skeleton(REPO / "recordings" / "takes" / "cmu_05_01.bvh")[0]

#: (name, parent, offset in cm) of the Bandai joint tree, bones along local X.
BANDAI_TREE = [
    ("joint_Root", None, (0, 0, 0)), ("Hips", "joint_Root", (0, 94, 0)),
    ("Spine", "Hips", (15.7, 0, 0)), ("Chest", "Spine", (9.0, -0.4, 0)),
    ("Neck", "Chest", (16.4, 0, 0)), ("Head", "Neck", (6.5, 0, 0)),
    ("Shoulder_L", "Chest", (13.0, -0.2, 5.0)), ("UpperArm_L", "Shoulder_L", (5.3, 0, 0)),
    ("LowerArm_L", "UpperArm_L", (24.3, 0, 0)), ("Hand_L", "LowerArm_L", (22.3, 0, 0)),
    ("Shoulder_R", "Chest", (13.0, -0.2, -5.0)), ("UpperArm_R", "Shoulder_R", (-5.3, 0, 0)),
    ("LowerArm_R", "UpperArm_R", (-24.3, 0, 0)), ("Hand_R", "LowerArm_R", (-22.3, 0, 0)),
    ("UpperLeg_L", "Hips", (-2.2, -6.5, 0)), ("LowerLeg_L", "UpperLeg_L", (39.1, 0, 0)),
    ("Foot_L", "LowerLeg_L", (41.0, 0, 0)), ("Toes_L", "Foot_L", (11.8, 0, 0)),
    ("UpperLeg_R", "Hips", (-2.2, 6.5, 0)), ("LowerLeg_R", "UpperLeg_R", (-39.1, 0, 0)),
    ("Foot_R", "LowerLeg_R", (-41.0, 0, 0)), ("Toes_R", "Foot_R", (-11.8, 0, 0)),
]


def bandai_like_motion(frames=5, seed=0) -> Motion:
    names = [n for n, _, _ in BANDAI_TREE]
    parents = [-1] + [names.index(p) for _, p, _ in BANDAI_TREE[1:]]
    skel = Skeleton(names, parents, 0.01 * np.array([o for _, _, o in BANDAI_TREE], float))
    rng = np.random.default_rng(seed)
    rot = matrix_from_rotvec(rng.normal(0, 0.6, (frames, len(names), 3)))
    pos = np.broadcast_to(skel.offsets_m, (frames, len(names), 3)).copy()
    pos[:, 1] += rng.normal(0, 0.3, (frames, 3))
    return Motion(skel, rot, pos, 30.0)


def test_targets_keep_the_cmu_bone_lengths_along_the_source_directions():
    source = bandai_like_motion()
    b_pos, b_names = world_positions(source), source.skeleton.names
    targets = {t.joint: t for t in direction_targets(source, CMU) if not np.any(t.offset_m)}
    rest = rest_pose(CMU)[1]
    assert set(targets) == set(CMU_FROM_BANDAI)
    for joint, bandai_joint in (("LeftForeArm", "LowerArm_L"), ("RightLeg", "LowerLeg_R"),
                                ("LeftFoot", "Foot_L"), ("Head", "Head")):
        parent = {"LeftForeArm": "LeftArm", "RightLeg": "RightUpLeg", "LeftFoot": "LeftLeg",
                  "Head": "Neck1"}[joint]
        bandai_parent = {"LeftForeArm": "UpperArm_L", "RightLeg": "UpperLeg_R",
                         "LeftFoot": "LowerLeg_L", "Head": "Neck"}[joint]
        step = targets[joint].world_m - targets[parent].world_m
        length = np.linalg.norm(rest[CMU.index(joint)] - rest[CMU.index(parent)])
        np.testing.assert_allclose(np.linalg.norm(step, axis=-1), length, rtol=1e-9)
        if bandai_parent != "Neck":     # Neck1 sits between the Bandai neck and head
            source_dir = b_pos[:, b_names.index(bandai_joint)] - b_pos[:, b_names.index(
                bandai_parent)]
            cosine = np.sum(step * source_dir, -1) / (length * np.linalg.norm(source_dir, axis=-1))
            np.testing.assert_allclose(cosine, 1.0, atol=1e-9)


def test_the_root_follows_the_source_hips_scaled_by_the_leg_lengths():
    source = bandai_like_motion()
    hips = next(t for t in direction_targets(source, CMU) if t.joint == "Hips")
    b_hips = world_positions(source)[:, source.skeleton.index("Hips")]
    ratio = hips.world_m / b_hips
    assert np.allclose(ratio, ratio.flat[0]) and 0.8 < ratio.flat[0] < 1.3


def test_tips_point_along_the_source_joints_rest_bones():
    source = bandai_like_motion()
    targets = direction_targets(source, CMU)
    tips = [t for t in targets if np.any(t.offset_m)]
    assert {t.joint for t in tips} == set(CMU_TIPS)
    k = source.skeleton.index("Hand_L")
    rot_w = forward_kinematics(source.skeleton.parents, source.rot_local, source.pos_local_m)[0]
    hand = next(t for t in targets if t.joint == "LeftHand" and not np.any(t.offset_m))
    tip = next(t for t in tips if t.joint == "LeftHand")
    step = tip.world_m - hand.world_m
    expected = rot_w[:, k] @ np.array([1.0, 0, 0])
    np.testing.assert_allclose(step / np.linalg.norm(step, axis=-1, keepdims=True), expected,
                               atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(step, axis=-1), np.linalg.norm(tip.offset_m))


def test_the_extra_cmu_spine_joint_sits_on_the_source_spine_at_the_cmu_fraction():
    source = bandai_like_motion()
    b_pos, b = world_positions(source), source.skeleton.index
    targets = {t.joint: t for t in direction_targets(source, CMU) if not np.any(t.offset_m)}
    rest = rest_pose(CMU)[1]
    chain = [CMU.index(n) for n in ("Hips", "Spine", "Spine1", "Neck")]
    lengths = np.linalg.norm(np.diff(rest[chain], axis=0), axis=-1)
    fraction = lengths[0] / lengths.sum()
    on_spine = polyline_point(b_pos[:, [b("Hips"), b("Spine"), b("Chest"), b("Neck")]],
                               fraction)
    step = targets["Spine"].world_m - targets["Hips"].world_m
    expected = on_spine - b_pos[:, b("Hips")]
    np.testing.assert_allclose(step / lengths[0],
                               expected / np.linalg.norm(expected, axis=-1, keepdims=True),
                               atol=1e-9)


def test_polyline_point_by_arc_length():
    line = np.array([[[0, 0, 0], [1, 0, 0], [1, 3, 0]]], float)
    np.testing.assert_allclose(polyline_point(line, 0.5), [[1, 1, 0]])
    np.testing.assert_allclose(polyline_point(line, 0.0), [[0, 0, 0]])
    np.testing.assert_allclose(polyline_point(line, 1.0), [[1, 3, 0]])
