"""A pantomap skeleton as a Unity humanoid: which joint drives each ``HumanBodyBones`` bone,
and each bone's local transform per frame, converted at this boundary to Unity's axes.

The mapping and its reasoning are documented in ``runtime/sinks/VMC.md``; the tables below are
the single source of it.

Bones
    Each mapped Unity bone takes the world rotation of one skeleton joint (its *rotation
    joint*) and sits at the world position of one joint (its *position joint*, usually the
    same). A Unity bone's local rotation is relative to its Unity parent, the nearest mapped
    ancestor in `HUMAN_BODY_BONE_PARENTS`: ``rot_local_u = G'_parent^T G'_u``. Where the
    skeleton has joints between the two (CMU's LHipJoint between Hips and LeftUpLeg), their
    local rotations are thereby folded, in order, into the child bone's: ``G'_u`` is the
    forward-kinematics product of every local rotation down to the rotation joint.
Rest pose
    A Unity bone's local rotation is relative to the T-pose, where every local rotation of a
    normalised (VRM) humanoid is the identity, with legs straight down and arms straight out.
    pantomap's rest pose is the skeleton's own (every local rotation the identity,
    `solver.skeleton`); where its bones point elsewhere, a constant rest alignment ``Q_u`` per
    bone (the smallest rotation taking the T-pose direction to the skeleton's rest direction,
    `CMU31_T_POSE`) makes ``G'_u = G_u Q_u``: the CMU rest pose splays each leg by ~20 degrees,
    so without it a performer standing straight would cross the avatar's legs.
Root
    The Unity root (``/VMC/Ext/Root/Pos``) is the Hips' point on the floor (world ``y = 0``)
    turned by the Hips' heading about world up; the Hips bone is relative to it (its height and
    its tilt), so root and Hips compose to the Hips' world pose, as a VMC performer sends them.
Unity's axes
    Unity is left-handed, Y up, metres, the avatar facing +Z with its left hand at -X. pantomap
    is right-handed, Y up; the CMU skeleton faces +Z with its left side at +X. Mirroring X,
    ``S = diag(-1, 1, 1)``, maps one to the other: a position ``(x, y, z) -> (-x, y, z)``, a
    rotation ``M -> S M S``, which for a quaternion is ``(x, y, z, w) -> (x, -y, -z, w)``
    (`UNITY_FROM_WORLD`, tested). Unity writes quaternions ``(x, y, z, w)``, scalar last.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.kinematics import forward_kinematics
from solver.rotations import heading_from_matrix, matrix_from_rotvec, quat_from_matrix
from solver.rotations import yaw_matrix
from solver.skeleton import Skeleton

__all__ = ["HUMAN_BODY_BONE_PARENTS", "REQUIRED_HUMAN_BODY_BONES", "CMU31_TO_HUMAN_BODY_BONES",
           "CMU31_T_POSE", "UNITY_FROM_WORLD", "HumanoidMap", "humanoid_map", "HumanoidPose",
           "humanoid_pose", "unity_position", "unity_quat_xyzw"]

#: Unity's ``HumanBodyBones`` (all 55), each with its parent in the full humanoid hierarchy,
#: parents first. A bone whose parent is not mapped hangs from the nearest mapped ancestor
#: (no UpperChest: the shoulders and neck hang from Chest), as in a Unity avatar.
HUMAN_BODY_BONE_PARENTS: dict[str, str | None] = {
    "Hips": None,
    "LeftUpperLeg": "Hips", "LeftLowerLeg": "LeftUpperLeg", "LeftFoot": "LeftLowerLeg",
    "LeftToes": "LeftFoot",
    "RightUpperLeg": "Hips", "RightLowerLeg": "RightUpperLeg", "RightFoot": "RightLowerLeg",
    "RightToes": "RightFoot",
    "Spine": "Hips", "Chest": "Spine", "UpperChest": "Chest", "Neck": "UpperChest",
    "Head": "Neck", "LeftEye": "Head", "RightEye": "Head", "Jaw": "Head",
    "LeftShoulder": "UpperChest", "LeftUpperArm": "LeftShoulder",
    "LeftLowerArm": "LeftUpperArm", "LeftHand": "LeftLowerArm",
    "RightShoulder": "UpperChest", "RightUpperArm": "RightShoulder",
    "RightLowerArm": "RightUpperArm", "RightHand": "RightLowerArm",
    **{f"{side}{finger}{part}": (f"{side}Hand" if part == "Proximal" else
                                 f"{side}{finger}{prev}")
       for side in ("Left", "Right")
       for finger in ("Thumb", "Index", "Middle", "Ring", "Little")
       for part, prev in (("Proximal", ""), ("Intermediate", "Proximal"),
                          ("Distal", "Intermediate"))},
}

#: The bones every Unity humanoid avatar must have.
REQUIRED_HUMAN_BODY_BONES = (
    "Hips", "Spine", "Head",
    "LeftUpperLeg", "LeftLowerLeg", "LeftFoot", "RightUpperLeg", "RightLowerLeg", "RightFoot",
    "LeftUpperArm", "LeftLowerArm", "LeftHand", "RightUpperArm", "RightLowerArm", "RightHand")

#: The CMU 31-joint skeleton (the shared cmu31 BVHs, HDM05 converted to it, CMU ASF) as a
#: Unity humanoid: (HumanBodyBones bone, rotation joint, position joint). The five CMU joints
#: that are no row's rotation joint fold into the bone below them (VMC.md): LHipJoint and
#: RHipJoint into the upper legs, the lower Neck into Neck (upper neck Neck1), and LeftHand /
#: RightHand (the wrist twist) into the hands (whose rotation joints are the palms,
#: LeftFingerBase / RightFingerBase).
CMU31_TO_HUMAN_BODY_BONES: tuple[tuple[str, str, str], ...] = (
    ("Hips", "Hips", "Hips"),
    ("LeftUpperLeg", "LeftUpLeg", "LeftUpLeg"),
    ("LeftLowerLeg", "LeftLeg", "LeftLeg"),
    ("LeftFoot", "LeftFoot", "LeftFoot"),
    ("LeftToes", "LeftToeBase", "LeftToeBase"),
    ("RightUpperLeg", "RightUpLeg", "RightUpLeg"),
    ("RightLowerLeg", "RightLeg", "RightLeg"),
    ("RightFoot", "RightFoot", "RightFoot"),
    ("RightToes", "RightToeBase", "RightToeBase"),
    ("Spine", "LowerBack", "LowerBack"),
    ("Chest", "Spine", "Spine"),
    ("UpperChest", "Spine1", "Spine1"),
    ("Neck", "Neck1", "Neck"),                         # lower and upper neck, at the neck base
    ("Head", "Head", "Head"),
    ("LeftShoulder", "LeftShoulder", "LeftShoulder"),
    ("LeftUpperArm", "LeftArm", "LeftArm"),
    ("LeftLowerArm", "LeftForeArm", "LeftForeArm"),
    ("LeftHand", "LeftFingerBase", "LeftHand"),        # wrist twist and palm, at the wrist
    ("LeftThumbProximal", "LThumb", "LThumb"),
    ("LeftIndexProximal", "LeftHandIndex1", "LeftHandIndex1"),
    ("RightShoulder", "RightShoulder", "RightShoulder"),
    ("RightUpperArm", "RightArm", "RightArm"),
    ("RightLowerArm", "RightForeArm", "RightForeArm"),
    ("RightHand", "RightFingerBase", "RightHand"),
    ("RightThumbProximal", "RThumb", "RThumb"),
    ("RightIndexProximal", "RightHandIndex1", "RightHandIndex1"),
)

#: Bones of the CMU mapping whose T-pose direction is fixed: (bone, the bone whose position is
#: its tip, its direction in the T-pose, pantomap world axes, avatar facing +Z, left at +X).
CMU31_T_POSE: tuple[tuple[str, str, tuple[float, float, float]], ...] = (
    ("LeftUpperLeg", "LeftLowerLeg", (0.0, -1.0, 0.0)),
    ("LeftLowerLeg", "LeftFoot", (0.0, -1.0, 0.0)),
    ("RightUpperLeg", "RightLowerLeg", (0.0, -1.0, 0.0)),
    ("RightLowerLeg", "RightFoot", (0.0, -1.0, 0.0)),
    ("LeftUpperArm", "LeftLowerArm", (1.0, 0.0, 0.0)),
    ("LeftLowerArm", "LeftHand", (1.0, 0.0, 0.0)),
    ("RightUpperArm", "RightLowerArm", (-1.0, 0.0, 0.0)),
    ("RightLowerArm", "RightHand", (-1.0, 0.0, 0.0)),
)

#: Unity's axes from pantomap's world axes: mirror X (module docstring).
UNITY_FROM_WORLD = np.diag([-1.0, 1.0, 1.0])
UNITY_FROM_WORLD.setflags(write=False)

#: A rest direction further than this from its T-pose direction is not a T-pose-like rest.
_MAX_REST_ALIGN_RAD = np.radians(60.0)


@dataclass(frozen=True, eq=False)
class HumanoidMap:
    """How one skeleton drives Unity bones.

    bones : tuple of U HumanBodyBones names, in table order (parents first, the Hips first)
    parents : (U,) int, index of each bone's Unity parent in ``bones``, -1 for the Hips
    rot_joints : (U,) int, skeleton joint whose world rotation each bone takes
    pos_joints : (U,) int, skeleton joint at whose world position each bone sits
    rest_align : (U, 3, 3) constant ``Q_u`` (``G'_u = G_u Q_u``), the identity where the
        skeleton's rest pose already is the T-pose
    kind : ``"cmu31"`` or ``"unity names"``, how the map was made
    """

    bones: tuple[str, ...]
    parents: np.ndarray
    rot_joints: np.ndarray
    pos_joints: np.ndarray
    rest_align: np.ndarray
    kind: str


def _rotation_between(from_dir: np.ndarray, to_dir: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``from_dir`` to unit vector ``to_dir``."""
    axis = np.cross(from_dir, to_dir)
    angle = np.arctan2(np.linalg.norm(axis), np.dot(from_dir, to_dir))
    norm = np.linalg.norm(axis)
    return matrix_from_rotvec(axis / norm * angle if norm > 0 else np.zeros(3))


def _unity_parents(bones: list[str]) -> np.ndarray:
    present = {b: i for i, b in enumerate(bones)}
    parents = []
    for bone in bones:
        parent = HUMAN_BODY_BONE_PARENTS[bone]
        while parent is not None and parent not in present:
            parent = HUMAN_BODY_BONE_PARENTS[parent]
        parents.append(-1 if parent is None else present[parent])
    return np.array(parents, dtype=np.int64)


def _describe(skeleton: Skeleton) -> str:
    names = skeleton.names
    shown = ", ".join(names[:8]) + (", ..." if len(names) > 8 else "")
    return f"the {len(names)}-joint skeleton ({shown})"


def humanoid_map(skeleton: Skeleton) -> HumanoidMap:
    """The Unity mapping of a skeleton: `CMU31_TO_HUMAN_BODY_BONES` if it has the CMU joints,
    else every joint named exactly like a HumanBodyBones bone (the rest pose taken as the
    T-pose) if the names cover `REQUIRED_HUMAN_BODY_BONES`.

    Raises
    ------
    ValueError
        If neither applies (the message names the skeleton and the missing bones), or a CMU
        rest pose is too far from a T-pose to align.
    """
    names = set(skeleton.names)
    cmu_joints = {j for _, rot, pos in CMU31_TO_HUMAN_BODY_BONES for j in (rot, pos)}
    if cmu_joints <= names:
        rows = list(CMU31_TO_HUMAN_BODY_BONES)
        kind = "cmu31"
    else:
        missing = [b for b in REQUIRED_HUMAN_BODY_BONES if b not in names]
        if missing:
            raise ValueError(
                f"cannot map {_describe(skeleton)} to a Unity humanoid: it is not the CMU "
                f"31-joint skeleton and its joint names are not Unity HumanBodyBones names "
                f"(missing {', '.join(missing)})")
        rows = [(b, b, b) for b in HUMAN_BODY_BONE_PARENTS if b in names]
        kind = "unity names"
    bones = [row[0] for row in rows]
    rot_joints = np.array([skeleton.index(row[1]) for row in rows], dtype=np.int64)
    pos_joints = np.array([skeleton.index(row[2]) for row in rows], dtype=np.int64)
    rest_align = np.broadcast_to(np.eye(3), (len(bones), 3, 3)).copy()
    if kind == "cmu31":
        num = skeleton.num_joints
        _, rest_pos = forward_kinematics(skeleton.parents,
                                         np.broadcast_to(np.eye(3), (num, 3, 3)),
                                         skeleton.offsets_m)
        for bone, tip, t_pose_dir in CMU31_T_POSE:
            u, v = bones.index(bone), bones.index(tip)
            rest_dir = rest_pos[pos_joints[v]] - rest_pos[pos_joints[u]]
            rest_dir = rest_dir / np.linalg.norm(rest_dir)
            target = np.asarray(t_pose_dir, dtype=float)
            if np.arccos(np.clip(np.dot(rest_dir, target), -1.0, 1.0)) > _MAX_REST_ALIGN_RAD:
                raise ValueError(f"cannot map {_describe(skeleton)} to a Unity humanoid: its "
                                 f"{bone} points along {np.round(rest_dir, 2).tolist()} at "
                                 "rest, too far from a T-pose")
            rest_align[u] = _rotation_between(target, rest_dir)
    for array in (rot_joints, pos_joints, rest_align):
        array.setflags(write=False)
    parents = _unity_parents(bones)
    parents.setflags(write=False)
    return HumanoidMap(tuple(bones), parents, rot_joints, pos_joints, rest_align, kind)


@dataclass(frozen=True, eq=False)
class HumanoidPose:
    """One frame of a Unity humanoid, still in pantomap's world axes (right-handed, Y up, m).

    root_rot : (3, 3) the root's rotation (the Hips' heading about world up)
    root_pos_m : (3,) the root's position (the Hips' point on the floor, y = 0)
    rot_local : (U, 3, 3) each bone relative to its Unity parent; the Hips to the root
    pos_local_m : (U, 3) each bone's position in its Unity parent's frame; the Hips in the
        root's
    """

    root_rot: np.ndarray
    root_pos_m: np.ndarray
    rot_local: np.ndarray
    pos_local_m: np.ndarray


def humanoid_pose(hmap: HumanoidMap, skeleton: Skeleton, rot_local: np.ndarray,
                  pos_local_m: np.ndarray, world: tuple[np.ndarray, np.ndarray] | None = None
                  ) -> HumanoidPose:
    """The Unity bones' local transforms of one skeleton pose (module docstring).

    rot_local : (J, 3, 3), pos_local_m : (J, 3), as in `runtime.types.pose_frame.PoseFrame`;
    world : their world transforms (rot_world, pos_world_m) if already known.
    """
    rot_world, pos_world = world if world is not None else forward_kinematics(
        skeleton.parents, rot_local, pos_local_m)
    bone_rot = rot_world[hmap.rot_joints] @ hmap.rest_align          # G'_u, (U, 3, 3)
    bone_pos = pos_world[hmap.pos_joints]                             # (U, 3)
    heading = heading_from_matrix(bone_rot[0])
    root_rot = yaw_matrix(heading)
    root_pos = bone_pos[0] * np.array([1.0, 0.0, 1.0])
    parent_rot = np.concatenate([root_rot[None], bone_rot[hmap.parents[1:]]])
    parent_pos = np.concatenate([root_pos[None], bone_pos[hmap.parents[1:]]])
    parent_rot_t = np.swapaxes(parent_rot, -1, -2)
    local_rot = parent_rot_t @ bone_rot
    local_pos = np.einsum("uab,ub->ua", parent_rot_t, bone_pos - parent_pos)
    return HumanoidPose(root_rot, root_pos, local_rot, local_pos)


def unity_position(pos_world: np.ndarray) -> np.ndarray:
    """Positions in Unity's axes: ``(x, y, z) -> (-x, y, z)``. (..., 3) -> (..., 3)."""
    return np.asarray(pos_world, dtype=float) * np.array([-1.0, 1.0, 1.0])


def unity_quat_xyzw(rot_world: np.ndarray) -> np.ndarray:
    """Rotations in Unity's axes as Unity quaternions ``(x, y, z, w)``, ``w >= 0``.

    The rotation ``M`` becomes ``S M S`` (`UNITY_FROM_WORLD`); on the quaternion
    ``(w, x, y, z)`` of ``M`` that is ``(x, -y, -z, w)``. (..., 3, 3) -> (..., 4).
    """
    q = quat_from_matrix(rot_world)
    return np.stack([q[..., 1], -q[..., 2], -q[..., 3], q[..., 0]], axis=-1)
