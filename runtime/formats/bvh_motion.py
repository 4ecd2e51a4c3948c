"""BVH and `Motion`: the conversion at the boundary to the project convention
(`solver.conventions`): metres, radians, rotation matrices.

BVH rotation channels multiply in the order listed, so ``Zrotation Yrotation Xrotation`` is
``R = Rz @ Ry @ Rx`` (`solver.rotations.matrix_from_euler` with order ``"ZYX"``). A position
channel replaces the matching coordinate of the joint's OFFSET for that frame, on the root and
on any other joint. A file's unit is inferred from the skeleton's height (`infer_unit_m`).
"""

from __future__ import annotations

import warnings

import numpy as np

from runtime.formats.bvh_file import BvhFile, channel_columns
from runtime.formats.bvh_parse import read_bvh
from solver.conventions import (METRES_PER_CM, METRES_PER_CMU_ASF_UNIT, METRES_PER_INCH,
                                METRES_PER_MM, UP_AXIS_INDEX)
from solver.kinematics import forward_kinematics
from solver.rotations import euler_from_matrix, matrix_from_euler
from solver.skeleton import Motion, Skeleton

__all__ = ["infer_unit_m", "frame_rate", "skeleton_from_bvh", "motion_from_bvh",
           "bvh_from_motion", "load_bvh_motion", "CANDIDATE_UNITS_M", "TYPICAL_HEIGHT_M"]

#: Units a BVH file may be in (metres per file unit), the candidates of `infer_unit_m`.
CANDIDATE_UNITS_M = {"metre": 1.0, "centimetre": METRES_PER_CM, "millimetre": METRES_PER_MM,
                     "inch": METRES_PER_INCH, "CMU ASF unit": METRES_PER_CMU_ASF_UNIT}
#: Rest height of an adult in metres, which `infer_unit_m` matches the skeleton against.
TYPICAL_HEIGHT_M = 1.7
#: Relative distance to a whole number of Hz within which `frame_rate` snaps to it.
_RATE_SNAP = 1e-5
#: Frames of the motion that `infer_unit_m` looks at, at most.
_HEIGHT_SAMPLE_FRAMES = 200


def _height(bvh: BvhFile) -> float:
    """How tall the skeleton stands, in file units: the largest extent along world up of the
    joints and end sites, over the rest pose and up to `_HEIGHT_SAMPLE_FRAMES` evenly spaced
    frames.

    The rest pose has identity rotations and every joint at its OFFSET.
    """
    picks = np.linspace(0, bvh.num_frames - 1, min(bvh.num_frames, _HEIGHT_SAMPLE_FRAMES))
    sample = motion_from_bvh(BvhFile(bvh.joints, bvh.frame_time_s,
                                     bvh.frames[np.unique(picks.round().astype(int))]), 1.0)
    offsets = np.array([j.offset for j in bvh.joints])
    rot = np.concatenate([np.broadcast_to(np.eye(3), (1, len(offsets), 3, 3)), sample.rot_local])
    pos = np.concatenate([offsets[None], sample.pos_local_m])
    rot_world, pos_world = forward_kinematics(bvh.parents, rot, pos)
    ends = [pos_world[:, k] + rot_world[:, k] @ j.end_site
            for k, j in enumerate(bvh.joints) if j.end_site is not None]
    points = np.concatenate([pos_world, np.reshape(np.stack(ends, axis=1) if ends else [],
                                                   (len(pos), -1, 3))], axis=1)
    return float(np.ptp(points[..., UP_AXIS_INDEX], axis=1).max())


def infer_unit_m(bvh: BvhFile) -> float:
    """Guess the file's length unit, in metres per file unit (BVH does not state one).

    Rule: take the skeleton's height H in file units, the largest extent along world Y of its
    joints and end sites (`solver.kinematics.forward_kinematics`) over two kinds of pose:

    * the rest pose (identity rotations, every joint at its OFFSET), and
    * up to 200 evenly spaced frames of the motion itself (position channels included).

    Return the candidate unit u of `CANDIDATE_UNITS_M` (metre, cm, mm, inch, CMU ASF unit)
    whose height ``H * u`` is nearest `TYPICAL_HEIGHT_M` (1.7 m) in log ratio, i.e. minimising
    ``|log(H * u / 1.7)|``. A skeleton of zero height gives 1.0 (metres).

    The animated frames are needed because not every rest pose stands upright: the Bandai
    skeleton's bones point along X at rest, so its rest Y extent is only ~100 cm (which alone
    would choose inches), while it stands 125-174 cm tall in its frames. The cmu31 BVHs
    (rest height ~26-31 units, up to ~34 in motion) come out in CMU ASF units (0.0564 m),
    the Bandai BVHs in centimetres.
    """
    height = _height(bvh)
    if not height > 0.0:
        return 1.0
    units = np.array(list(CANDIDATE_UNITS_M.values()))
    return float(units[np.argmin(np.abs(np.log(height * units / TYPICAL_HEIGHT_M)))])


def _check_unit(unit_m: float) -> float:
    unit_m = float(unit_m)
    if not (np.isfinite(unit_m) and unit_m > 0.0):
        raise ValueError(f"unit_m must be a positive number of metres, got {unit_m}")
    return unit_m


def frame_rate(frame_time_s: float) -> float:
    """Frames per second of a BVH ``Frame Time``. Files round the frame time (0.0083333 for
    120 Hz gives 120.0005 Hz), so a rate within `_RATE_SNAP` (relative) of a whole number is
    taken as that whole number."""
    fps = 1.0 / frame_time_s
    whole = round(fps)
    return float(whole) if whole > 0 and abs(fps - whole) <= _RATE_SNAP * fps else fps


def skeleton_from_bvh(bvh: BvhFile, unit_m: float) -> Skeleton:
    """The rest skeleton: ``offsets_m = OFFSET * unit_m``, ``end_sites_m = End Site * unit_m``
    (NaN rows for joints without one). unit_m: metres per file unit."""
    unit_m = _check_unit(unit_m)
    ends = np.array([np.full(3, np.nan) if j.end_site is None else j.end_site
                     for j in bvh.joints])
    offsets = np.array([j.offset for j in bvh.joints])
    return Skeleton(bvh.names, bvh.parents, offsets * unit_m, ends * unit_m)


def motion_from_bvh(bvh: BvhFile, unit_m: float | None = None) -> Motion:
    """Convert a BVH file's frames to a `Motion` in metres and radians.

    Parameters
    ----------
    bvh : BvhFile
    unit_m : float or None
        Metres per file unit; None uses `infer_unit_m`.

    Returns
    -------
    Motion
        ``rot_local`` (T, J, 3, 3): each joint's rotation channels multiplied in file order
        (identity for a joint without any). ``pos_local_m`` (T, J, 3): the joint's OFFSET with
        the coordinates that have a position channel replaced by that channel's value, times
        ``unit_m`` (for the root this is its world position). fps: `frame_rate`.
    """
    unit_m = infer_unit_m(bvh) if unit_m is None else _check_unit(unit_m)
    skeleton = skeleton_from_bvh(bvh, unit_m)
    angles = np.radians(bvh.frames)
    num_frames, num_joints = bvh.num_frames, len(bvh.joints)
    rot = np.empty((num_frames, num_joints, 3, 3))
    pos = np.empty((num_frames, num_joints, 3))
    for j, (joint, cols) in enumerate(zip(bvh.joints, channel_columns(bvh))):
        rot[:, j] = matrix_from_euler(angles[:, cols.rot_cols], cols.rot_order)
        pos[:, j] = joint.offset
        pos[:, j, cols.pos_axes] = bvh.frames[:, cols.pos_cols]
    return Motion(skeleton, rot, pos * unit_m, frame_rate(bvh.frame_time_s))


def bvh_from_motion(motion: Motion, template: BvhFile, unit_m: float) -> BvhFile:
    """Write a `Motion` as BVH frames on a template's joints.

    The result has the template's joints (names, OFFSETs, channel order, end sites). For each
    joint, its rotation channels get the Euler angles (degrees) of ``motion.rot_local`` in the
    template's channel order (`solver.rotations.euler_from_matrix`), and its position channels
    get ``motion.pos_local_m / unit_m``. What the template has no channel for is not written:
    a joint without rotation channels keeps the identity, and a coordinate without a position
    channel keeps the template's OFFSET. The frame time is ``1 / motion.fps`` (the template's
    own value when that gives the same fps).

    Parameters
    ----------
    motion : Motion
        Its skeleton's joint names and parents must equal the template's.
    template : BvhFile
    unit_m : float
        Metres per file unit of the output.

    Raises
    ------
    ValueError
        If the joints differ from the template's, or a joint has 1 or 2 rotation channels
        (writing needs 0 or 3 distinct axes).
    """
    unit_m = _check_unit(unit_m)
    if motion.skeleton.names != template.names:
        raise ValueError(f"the motion's joints {motion.skeleton.names} differ from the BVH "
                         f"template's {template.names}")
    if not np.array_equal(motion.skeleton.parents, template.parents):
        raise ValueError("motion and BVH template have the same joint names but different "
                         "parents")
    frames = np.empty((motion.num_frames, template.num_channels))
    for j, (joint, cols) in enumerate(zip(template.joints, channel_columns(template))):
        if len(cols.rot_cols) in (1, 2):
            raise ValueError(f"joint {joint.name!r} has {len(cols.rot_cols)} rotation "
                             "channels: writing BVH supports joints with 0 or 3")
        if cols.rot_cols:
            with warnings.catch_warnings():
                # SciPy warns at gimbal lock; the angles it returns still give the matrix.
                warnings.filterwarnings("ignore", message="Gimbal lock detected")
                angles = euler_from_matrix(motion.rot_local[:, j], cols.rot_order)
            frames[:, cols.rot_cols] = np.degrees(angles)
        frames[:, cols.pos_cols] = motion.pos_local_m[:, j, cols.pos_axes] / unit_m
    same_rate = motion.fps == frame_rate(template.frame_time_s)
    return BvhFile(template.joints, template.frame_time_s if same_rate else 1.0 / motion.fps,
                   frames)


def load_bvh_motion(path, unit_m: float | None = None) -> tuple[Motion, BvhFile, float]:
    """Read a BVH file and convert it: returns the motion, the raw file and the unit used
    (metres per file unit; `infer_unit_m` when ``unit_m`` is None)."""
    bvh = read_bvh(path)
    unit_m = infer_unit_m(bvh) if unit_m is None else _check_unit(unit_m)
    return motion_from_bvh(bvh, unit_m), bvh, unit_m

