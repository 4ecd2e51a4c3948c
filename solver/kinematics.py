"""Forward kinematics and the Jacobians of points on bones, batched over frames.

Frames: ``rot_local[j]`` maps joint j's frame to its parent's, ``pos_local[j]`` is joint j's
origin in its parent's frame; ``rot_world``/``pos_world`` map joint frames to the world.
"""

from __future__ import annotations

import numpy as np

from solver.kernels import joint_chain


def is_topological(parents: np.ndarray) -> bool:
    """True for a joint tree in topological order: ``-1`` for joint 0 only, each other
    joint's parent an earlier joint."""
    p = np.asarray(parents)
    return bool(p.ndim == 1 and len(p) and p[0] == -1 and np.all(p[1:] >= 0)
                and np.all(p[1:] < np.arange(1, len(p))))


_CHECKED_PARENTS: dict[bytes, np.ndarray] = {}


def checked_parents(parents: np.ndarray) -> np.ndarray:
    """``parents`` as contiguous int64, checked once per joint tree: ``-1`` for joint 0 only,
    each parent before its children (what `forward_kinematics` needs)."""
    parents = np.asarray(parents)
    key = parents.dtype.char.encode() + parents.tobytes()
    if key not in _CHECKED_PARENTS:
        p = np.array(parents, dtype=np.int64)
        if not is_topological(p):
            raise ValueError("parents must be -1 for joint 0 and an earlier joint for the rest")
        p.setflags(write=False)
        _CHECKED_PARENTS[key] = p
    return _CHECKED_PARENTS[key]


def forward_kinematics(parents: np.ndarray, rot_local: np.ndarray, pos_local: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Global joint rotations and positions (`solver.kernels.joint_chain`).

    parents : (J,) int, ``-1`` for the root (joint 0 only), each parent before its children
    rot_local : (..., J, 3, 3)
    pos_local : (..., J, 3)
    Returns rot_world (..., J, 3, 3) and pos_world (..., J, 3).
    """
    parents = checked_parents(parents)
    num_joints = len(parents)
    rot = np.asarray(rot_local, dtype=float)
    pos = np.asarray(pos_local, dtype=float)
    if rot.shape[:-3] != pos.shape[:-2]:
        lead = np.broadcast_shapes(rot.shape[:-3], pos.shape[:-2])
        rot = np.broadcast_to(rot, lead + rot.shape[-3:])
        pos = np.broadcast_to(pos, lead + pos.shape[-2:])
    lead = rot.shape[:-3]
    rot = np.ascontiguousarray(rot).reshape(-1, num_joints, 3, 3)
    pos = np.ascontiguousarray(pos).reshape(-1, num_joints, 3)
    rot_world, pos_world = joint_chain(parents, rot, pos)
    return (rot_world.reshape(lead + (num_joints, 3, 3)),
            pos_world.reshape(lead + (num_joints, 3)))


_ANCESTORS: dict[bytes, np.ndarray] = {}


def ancestor_mask(parents: np.ndarray) -> np.ndarray:
    """(J, J) bool: ``mask[i, j]`` is True when joint j is joint i or one of its ancestors.
    Read-only, computed once per joint tree."""
    key = np.asarray(parents, dtype=np.int64).tobytes()
    if key not in _ANCESTORS:
        mask = _ancestor_mask(parents)
        mask.setflags(write=False)
        _ANCESTORS[key] = mask
    return _ANCESTORS[key]


def _ancestor_mask(parents: np.ndarray) -> np.ndarray:
    n = len(parents)
    mask = np.zeros((n, n), dtype=bool)
    for i, p in enumerate(parents):
        if p >= 0:
            mask[i] = mask[p]
        mask[i, i] = True
    return mask


def points_world(rot_world: np.ndarray, pos_world: np.ndarray, joints: np.ndarray,
                 offsets_local: np.ndarray) -> np.ndarray:
    """World positions of points fixed on bones.

    rot_world : (..., J, 3, 3), pos_world : (..., J, 3) from `forward_kinematics`
    joints : (P,) int, the joint each point rides on
    offsets_local : (P, 3), each point in its joint's frame (same length unit as pos_world)
    Returns (..., P, 3).
    """
    joints = np.asarray(joints, dtype=np.int64)
    return pos_world[..., joints, :] + np.einsum(
        "...pab,pb->...pa", rot_world[..., joints, :, :], np.asarray(offsets_local, float))


def point_jacobian(rot_world: np.ndarray, pos_world: np.ndarray, ancestors: np.ndarray,
                   joints: np.ndarray, points: np.ndarray,
                   rot_tangent: np.ndarray | None = None) -> np.ndarray:
    """Jacobian of points on bones with respect to every joint's rotation parameters.

    Each joint's local rotation is parameterised as ``rot_local[j] = ref[j] @ exp(w[j])``
    (any fixed ``ref[j]``). Perturbing ``w[j]`` turns everything below joint j about its origin
    ``o_j``: ``d p / d w[j] = -skew(p - o_j) @ rot_world[j] @ right_jacobian(w[j])`` for the
    joints j on the point's chain, zero elsewhere. The derivative with respect to the root
    translation is the identity and is not included here.

    rot_world, pos_world : (..., J, 3, 3), (..., J, 3)
    ancestors : (J, J) bool from `ancestor_mask`
    joints : (P,) int; points : (..., P, 3) world positions (from `points_world`)
    rot_tangent : (..., J, 3, 3) ``right_jacobian(w)`` per joint; None means identity, the
        derivative at ``w = 0`` (a local perturbation ``rot_local[j] @ exp(dw)``)
    Returns (..., P, 3, J, 3): ``out[..., p, a, j, b] = d points[p, a] / d w[j, b]``.
    """
    frame_of_joint = rot_world if rot_tangent is None else rot_world @ rot_tangent
    lever = points[..., :, None, :] - pos_world[..., None, :, :]          # (..., P, J, 3)
    # -skew(d) @ M  ==  column-wise cross(M[:, b], d)
    cols = np.swapaxes(frame_of_joint, -1, -2)[..., None, :, :, :]       # (..., 1, J, 3b, 3a)
    jac = np.cross(cols, lever[..., :, :, None, :])                      # (..., P, J, 3b, 3a)
    jac = jac * ancestors[np.asarray(joints)][..., :, :, None, None]
    return np.moveaxis(jac, -1, -3)                                      # (..., P, 3a, J, 3b)


def orientation_jacobian(rot_world: np.ndarray, ancestors: np.ndarray, joints: np.ndarray,
                         rot_tangent: np.ndarray | None = None) -> np.ndarray:
    """Jacobian of joint frames' world rotations with respect to every joint's rotation
    parameters (``rot_local[k] = ref[k] @ exp(w[k])``), as world angular velocity:
    ``rot_world[j](w + dw) ~= exp(skew(omega)) @ rot_world[j]`` with
    ``omega = sum_k out[..., p, :, k, :] @ dw[k]`` and columns
    ``rot_world[k] @ right_jacobian(w[k])`` for the joints k on joint j's chain.

    rot_world : (..., J, 3, 3); ancestors : (J, J) from `ancestor_mask`; joints : (P,)
    rot_tangent : (..., J, 3, 3) or None (identity) as in `point_jacobian`
    Returns (..., P, 3, J, 3).
    """
    frame_of_joint = rot_world if rot_tangent is None else rot_world @ rot_tangent
    mask = ancestors[np.asarray(joints)][..., :, :, None, None]          # (P, J, 1, 1)
    jac = frame_of_joint[..., None, :, :, :] * mask                      # (..., P, J, 3, 3)
    return np.swapaxes(jac, -3, -2)                                      # (..., P, 3, J, 3)
