"""The pose representation: the one place that says what a pose vector holds (README, "The
pose representation").

A frame's pose is split into a *global* part, which the prior never sees, and a *feature*
vector ``y`` that the statistical model describes:

global part (free per-frame solver variables)
    ``root_pos_world_m`` (3,) — the body root's world position, metres;
    ``heading_rad`` — the body root's rotation about world up (Y), unwrapped over time so it is
    continuous (no ±180° jumps).
feature vector ``y`` (dy,) — invariant to where the performer stands and which way they face
    ``y[0:2]`` — the body root's *tilt*: its rotation after the heading is removed
    (``R_root = yaw(heading) @ exp([tilt_x, 0, tilt_z])``, the swing of a swing-twist split
    about Y), as the X and Z parts of a rotation vector, radians;
    ``y[2:]`` — for each *modelled* joint in skeleton order, its local rotation relative to a
    per-joint reference (the training set's mean rotation): ``R_j = ref_j @ exp(w_j)``, the
    rotation vector ``w_j`` in radians, kept continuous over each clip: where a joint turns
    through pi from its mean (a wrist bent back, a hip in a deep squat) the angle runs on past
    pi instead of flipping the axis (`solver.rotations.continuous_rotvecs`), so the vector has
    no jumps where Euler angles and principal rotation vectors wrap.

Joints that are not modelled keep a fixed rotation: joints that never move in the training
data (in the CMU skeleton: the hip joints, clavicles, index fingers), and any static joints
above the body root (the Bandai ``joint_Root``). Non-root joints keep their skeleton offsets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.conventions import UP_AXIS_INDEX, WORLD_UP
from solver.kernels import posed_rotations
from solver.kinematics import (ancestor_mask, forward_kinematics, orientation_jacobian,
                               point_jacobian, points_world)
from solver.rotations import (ROTATION_JUMP_RAD, chordal_mean, continuous_rotvecs, geodesic_angle,
                              heading_tilt_from_matrix, right_jacobian)
from solver.skeleton import Motion, Skeleton

#: A joint whose rotation stays within this angle (radians) of its mean over all training
#: frames is treated as static and not modelled.
STATIC_JOINT_TOLERANCE_RAD = np.deg2rad(0.05)
#: Indices of the tilt's rotation-vector components that the feature vector holds.
TILT_AXES = tuple(i for i in range(3) if i != UP_AXIS_INDEX)
NUM_TILT = len(TILT_AXES)
#: Per-frame global solver variables: root position (3) and heading (1).
NUM_GLOBAL = 4


@dataclass(frozen=True, eq=False)
class PoseLayout:
    """What the feature vector holds for one skeleton.

    skeleton : the joint tree
    body_root : index of the joint that carries the world translation and heading
    modelled : (J,) bool, joints whose rotation is in the feature vector
    reference_rot : (J, 3, 3), modelled joints: the rotation ``w_j`` is relative to;
        other joints: their fixed rotation
    """

    skeleton: Skeleton
    body_root: int
    modelled: np.ndarray
    reference_rot: np.ndarray

    @property
    def modelled_joints(self) -> np.ndarray:
        return np.flatnonzero(self.modelled)

    @property
    def num_features(self) -> int:
        return NUM_TILT + 3 * int(self.modelled.sum())

    def feature_names(self) -> list[str]:
        """Human-readable name of each feature dimension, e.g. ``LeftLeg.w_x``."""
        root = self.skeleton.names[self.body_root]
        names = [f"{root}.tilt_{'xyz'[a]}" for a in TILT_AXES]
        for j in self.modelled_joints:
            names += [f"{self.skeleton.names[j]}.w_{a}" for a in "xyz"]
        return names


@dataclass(frozen=True, eq=False)
class PoseFeatures:
    """A motion in the pose representation: T frames.

    root_pos_world_m : (T, 3); heading_rad : (T,), continuous; y : (T, dy)
    """

    root_pos_world_m: np.ndarray
    heading_rad: np.ndarray
    y: np.ndarray


def continuous_spans(motion: Motion, max_step_rad: float = ROTATION_JUMP_RAD
                     ) -> list[tuple[int, int]]:
    """Frame ranges ``[start, stop)`` of a motion between rotation glitches: frames where some
    joint's local rotation changes by more than ``max_step_rad`` since the previous frame
    (HDM05 has 180-degree hip flips in a few takes), which no real motion does at a capture
    rate. Each span is continuous and can be fitted or compared on its own."""
    step = geodesic_angle(motion.rot_local[1:], motion.rot_local[:-1])     # (T-1, J)
    cuts = np.flatnonzero(np.max(step, axis=1, initial=0.0) > max_step_rad) + 1
    bounds = np.concatenate([[0], cuts, [motion.num_frames]])
    return [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def find_body_root(motions: list[Motion]) -> int:
    """The first joint, walking down from joint 0 through single-child joints that never
    rotate, whose rotation moves. The joints above it keep the identity rotation; their
    translations, animated or not (three Bandai takes move ``joint_Root``), are folded into
    the body root's world position."""
    skeleton = motions[0].skeleton
    joint = 0
    while True:
        rot = np.concatenate([m.rot_local[:, joint] for m in motions])
        rotates = np.max(geodesic_angle(rot, np.eye(3))) > STATIC_JOINT_TOLERANCE_RAD
        children = skeleton.children(joint)
        if rotates or len(children) != 1:
            return joint
        joint = children[0]


def layout_from_motions(motions: list[Motion]) -> PoseLayout:
    """Choose the body root, the static joints and the reference rotations from data."""
    if not motions:
        raise ValueError("no motions to build a pose layout from")
    skeleton = motions[0].skeleton
    body_root = find_body_root(motions)
    rot = np.concatenate([m.rot_local for m in motions])            # (N, J, 3, 3)
    reference = chordal_mean(rot, axis=0)
    spread = np.max(geodesic_angle(rot, reference[None]), axis=0)   # (J,)
    modelled = spread > STATIC_JOINT_TOLERANCE_RAD
    above_root = np.zeros(skeleton.num_joints, dtype=bool)
    j = skeleton.parents[body_root]
    while j >= 0:
        above_root[j] = True
        j = skeleton.parents[j]
    modelled[body_root] = False
    modelled[above_root] = False
    reference = reference.copy()
    reference[above_root] = np.eye(3)
    reference[body_root] = np.eye(3)
    return PoseLayout(skeleton, body_root, modelled, reference)


def _root_offset_above(layout: PoseLayout) -> np.ndarray:
    """World position of the body root's parent frame origin (fixed joints above it)."""
    skeleton = layout.skeleton
    offset = np.zeros(3)
    j = skeleton.parents[layout.body_root]
    while j >= 0:
        offset = offset + skeleton.offsets_m[j]
        j = skeleton.parents[j]
    return offset


def features_from_motion(layout: PoseLayout, motion: Motion) -> PoseFeatures:
    """Split a motion into its global part and feature vectors (see the module docstring)."""
    r = layout.body_root
    heading, tilt = heading_tilt_from_matrix(motion.rot_local[:, r])
    heading = np.unwrap(heading)
    joints = layout.modelled_joints
    relative = np.swapaxes(layout.reference_rot[joints], -1, -2)[None] @ motion.rot_local[:, joints]
    w = continuous_rotvecs(relative)
    y = np.concatenate([tilt[:, TILT_AXES], w.reshape(motion.num_frames, -1)], axis=1)
    chain = [r]
    while layout.skeleton.parents[chain[-1]] >= 0:
        chain.append(layout.skeleton.parents[chain[-1]])
    root_pos = np.sum(motion.pos_local_m[:, chain], axis=1)   # joints above do not rotate
    return PoseFeatures(root_pos, heading, y)


def local_rotations(layout: PoseLayout, heading_rad: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Local joint rotations (..., J, 3, 3) from headings (...) and features (..., dy)
    (`solver.kernels.posed_rotations`)."""
    y = np.asarray(y, dtype=float)
    lead = y.shape[:-1]
    heading = np.empty(lead)
    heading[...] = heading_rad
    reference = np.ascontiguousarray(layout.reference_rot, dtype=float)
    rot = posed_rotations(reference, int(layout.body_root), UP_AXIS_INDEX,
                          heading.reshape(-1), layout.modelled_joints,
                          np.ascontiguousarray(y).reshape(-1, y.shape[-1]))
    return rot.reshape(lead + reference.shape)


def _rotation_parameters(y: np.ndarray) -> np.ndarray:
    """The rotation vectors the features hold (..., 1 + K, 3): the body root's tilt (no yaw
    component), then each modelled joint's."""
    lead = y.shape[:-1]
    out = np.zeros(lead + ((y.shape[-1] - NUM_TILT) // 3 + 1, 3))
    out[..., 0, TILT_AXES] = y[..., :NUM_TILT]
    out[..., 1:, :] = y[..., NUM_TILT:].reshape(lead + (-1, 3))
    return out


def local_translations(layout: PoseLayout, root_pos_world_m: np.ndarray) -> np.ndarray:
    """Local joint translations (..., J, 3): skeleton offsets, the body root's from its world
    position."""
    root_pos_world_m = np.asarray(root_pos_world_m, dtype=float)
    pos = np.empty(root_pos_world_m.shape[:-1] + layout.skeleton.offsets_m.shape)
    pos[...] = layout.skeleton.offsets_m
    pos[..., layout.body_root, :] = root_pos_world_m - _root_offset_above(layout)
    return pos


def motion_from_features(layout: PoseLayout, features: PoseFeatures, fps: float) -> Motion:
    """Inverse of `features_from_motion` (non-root translations become skeleton offsets)."""
    return Motion(layout.skeleton,
                  local_rotations(layout, features.heading_rad, features.y),
                  local_translations(layout, features.root_pos_world_m), fps)


def pose_forward(layout: PoseLayout, root_pos_world_m: np.ndarray, heading_rad: np.ndarray,
                 y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global joint rotations (..., J, 3, 3) and positions (..., J, 3) of poses."""
    return forward_kinematics(layout.skeleton.parents, local_rotations(layout, heading_rad, y),
                              local_translations(layout, root_pos_world_m))


def pose_point_jacobian(layout: PoseLayout, root_pos_world_m: np.ndarray,
                        heading_rad: np.ndarray, y: np.ndarray, joints: np.ndarray,
                        offsets_local_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions of points on bones and their Jacobian with respect to the pose.

    The pose parameters of a frame are ``q = [root_pos_world_m (3), heading_rad (1), y (dy)]``
    (`NUM_GLOBAL` + dy). joints : (P,), offsets_local_m : (P, 3) in each joint's frame.
    Returns points (..., P, 3) and jacobian (..., P, 3, 4 + dy).
    """
    y = np.asarray(y, dtype=float)
    lead = y.shape[:-1]
    rot_local = local_rotations(layout, heading_rad, y)
    rot_world, pos_world = forward_kinematics(layout.skeleton.parents, rot_local,
                                              local_translations(layout, root_pos_world_m))
    points = points_world(rot_world, pos_world, joints, offsets_local_m)
    r = layout.body_root
    chain, tangent = _chain_tangents(layout, y)
    ancestors = ancestor_mask(layout.skeleton.parents)[:, chain]
    jac_rot = point_jacobian(rot_world[..., chain, :, :], pos_world[..., chain, :], ancestors,
                             joints, points, tangent)                   # (..., P, 3, K, 3)
    num_points = len(np.atleast_1d(joints))
    jac = np.empty(lead + (num_points, 3, NUM_GLOBAL + layout.num_features))
    jac[..., :3] = np.eye(3)
    below_root = ancestors[np.asarray(joints), 0].astype(float)         # (P,)
    heading_axis = np.cross(WORLD_UP, points - pos_world[..., r:r + 1, :])
    jac[..., 3] = heading_axis * below_root[:, None]
    jac[..., 4:4 + NUM_TILT] = jac_rot[..., 0, TILT_AXES]
    jac[..., 4 + NUM_TILT:] = jac_rot[..., 1:, :].reshape(lead + (num_points, 3, -1))
    return points, jac



def _chain_tangents(layout: PoseLayout, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The body root and modelled joints (the pose's rotation parameters) and each one's
    right Jacobian at the current features: chain (K,), tangents (..., K, 3, 3)."""
    chain = np.concatenate([[layout.body_root], layout.modelled_joints])
    return chain, right_jacobian(_rotation_parameters(y))


def pose_orientation_jacobian(layout: PoseLayout, root_pos_world_m: np.ndarray,
                              heading_rad: np.ndarray, y: np.ndarray, joints: np.ndarray
                              ) -> tuple[np.ndarray, np.ndarray]:
    """World rotations of joints and their Jacobian with respect to the pose
    ``q = [root_pos_world_m (3), heading_rad (1), y (dy)]`` as world angular velocity
    (see `solver.kinematics.orientation_jacobian`).

    Returns rot_world (..., P, 3, 3) and jacobian (..., P, 3, 4 + dy).
    """
    y = np.asarray(y, dtype=float)
    lead = y.shape[:-1]
    joints = np.atleast_1d(np.asarray(joints, dtype=np.int64))
    rot_world, _ = pose_forward(layout, root_pos_world_m, heading_rad, y)
    chain, tangent = _chain_tangents(layout, y)
    ancestors = ancestor_mask(layout.skeleton.parents)[:, chain]
    jac_rot = orientation_jacobian(rot_world[..., chain, :, :], ancestors, joints, tangent)
    jac = np.zeros(lead + (len(joints), 3, NUM_GLOBAL + layout.num_features))
    below_root = ancestors[joints, 0].astype(float)
    jac[..., 3] = WORLD_UP * below_root[:, None]
    jac[..., 4:4 + NUM_TILT] = jac_rot[..., 0, TILT_AXES]
    jac[..., 4 + NUM_TILT:] = jac_rot[..., 1:, :].reshape(lead + (len(joints), 3, -1))
    return rot_world[..., joints, :, :], jac
