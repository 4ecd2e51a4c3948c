"""Acclaim ASF (skeleton) and AMC (motion) files, as CMU and HDM05 publish them.

`read_asf` and `read_amc` keep the files' own numbers (ASF length units, degrees or radians);
`skeleton_from_asf` and `motion_from_asf_amc` convert to the project's `Skeleton`/`Motion` in
the world convention (Y up, metres; ``metres per ASF unit = 0.0254 / (:units length)``, so
``length 0.45`` gives `solver.conventions.METRES_PER_CMU_ASF_UNIT`).

Conversion to a joint tree (BVH style, world-aligned rest frames)
    Joint 0 is the root; every bone becomes a joint at the bone's *start*, with local rotation
    ``C M C^-1`` and offset = the parent bone's ``direction * length`` (zero for children of
    the root), so each child starts at the true end of its parent bone. A leaf bone's tip is
    its joint's end site. Joint names follow the converted CMU BVHs (`BVH_JOINT_NAMES`), in the
    depth-first order of ``:hierarchy``, which is the order of the shared cmu31 BVH files.
Parsing and the files' own geometry: `runtime.formats.asf_amc_text`, `runtime.formats.asf`
and `runtime.formats.amc`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from runtime.formats.amc import read_amc
from runtime.formats.asf import read_asf
from runtime.formats.asf_amc_text import AmcMotion, AsfBone, AsfSkeleton
from solver.errors import InputError
from solver.rotations import matrix_from_euler
from solver.skeleton import Motion, Skeleton

__all__ = [
    "AsfBone", "AsfSkeleton", "AmcMotion", "BVH_JOINT_NAMES", "read_asf", "read_amc",
    "skeleton_from_asf", "motion_from_asf_amc", "find_asf_for_amc", "load_asf_amc_motion",
    "bvh_template_from_asf", "bvh_from_asf_amc",
]

#: ASF bone name -> joint name in the converted CMU BVHs (Bruce Hahne's MotionBuilder-friendly
#: names, with ``LeftHandIndex1`` for the fingers). Bones not listed keep their ASF name.
BVH_JOINT_NAMES: dict[str, str] = {"root": "Hips"}
for _side, _long, _short in (("l", "Left", "L"), ("r", "Right", "R")):
    BVH_JOINT_NAMES.update({
        f"{_side}hipjoint": f"{_short}HipJoint", f"{_side}femur": f"{_long}UpLeg",
        f"{_side}tibia": f"{_long}Leg", f"{_side}foot": f"{_long}Foot",
        f"{_side}toes": f"{_long}ToeBase", f"{_side}clavicle": f"{_long}Shoulder",
        f"{_side}humerus": f"{_long}Arm", f"{_side}radius": f"{_long}ForeArm",
        f"{_side}wrist": f"{_long}Hand", f"{_side}hand": f"{_long}FingerBase",
        f"{_side}fingers": f"{_long}HandIndex1", f"{_side}thumb": f"{_short}Thumb",
    })
BVH_JOINT_NAMES.update({"lowerback": "LowerBack", "upperback": "Spine", "thorax": "Spine1",
                        "lowerneck": "Neck", "upperneck": "Neck1", "head": "Head"})
del _side, _long, _short

_BVH_ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation",
                      "Xrotation")
_BVH_JOINT_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")


# --- conversion ------------------------------------------------------------------------------

def _axis_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Rotation with the first listed axis applied first. angles: (..., k) radians."""
    angles = np.asarray(angles, dtype=float)
    return matrix_from_euler(angles[..., ::-1], order[::-1])


def _joint_names(asf: AsfSkeleton) -> list[str]:
    names = [BVH_JOINT_NAMES["root"]]
    names += [BVH_JOINT_NAMES.get(b.name.lower(), b.name) for b in asf.bones]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InputError(asf.source, f"bone names collide with the converted joint names: "
                         f"{', '.join(dup)}")
    return names


def _geometry(asf: AsfSkeleton):
    """Joint names, parents, offsets and end sites (ASF units, end sites NaN where none)."""
    names = _joint_names(asf)
    index = {"root": 0}
    index.update((b.name, i + 1) for i, b in enumerate(asf.bones))
    parents = np.array([-1] + [index[b.parent] for b in asf.bones], dtype=np.int64)
    offsets = np.zeros((len(names), 3))
    offsets[0] = asf.root_position
    for i, b in enumerate(asf.bones):
        if b.parent != "root":
            parent = asf.bones[index[b.parent] - 1]
            offsets[i + 1] = parent.direction * parent.length
    ends = np.full((len(names), 3), np.nan)
    has_child = np.zeros(len(names), dtype=bool)
    has_child[parents[1:]] = True
    for i, b in enumerate(asf.bones):
        if not has_child[i + 1]:
            ends[i + 1] = b.direction * b.length
    return names, parents, offsets, ends


def skeleton_from_asf(asf: AsfSkeleton) -> Skeleton:
    """The joint tree of the ASF in metres: joint 0 is the root (``Hips``), then one joint per
    bone at the bone's start, named by `BVH_JOINT_NAMES`; the ASF's bone names (and
    ``root``) are the joints' aliases."""
    names, parents, offsets, ends = _geometry(asf)
    aliases = dict(zip(["root"] + [b.name for b in asf.bones], names))
    return Skeleton(tuple(names), parents, offsets * asf.unit_m, ends * asf.unit_m, aliases)


def _radians(values: np.ndarray, unit: str) -> np.ndarray:
    return np.radians(values) if unit == "deg" else np.asarray(values, dtype=float)


def motion_from_asf_amc(asf: AsfSkeleton, amc: AmcMotion, fps: float = 120.0) -> Motion:
    """The AMC motion on `skeleton_from_asf` (world convention, metres). AMC files do not say
    their frame rate; CMU and HDM05 capture at 120 Hz."""
    source = amc.source or asf.source
    try:
        rate = float(fps)
    except (TypeError, ValueError):
        rate = math.nan
    if not (math.isfinite(rate) and rate > 0):
        raise InputError("fps", f"must be a positive number, got {fps!r}")
    skeleton = skeleton_from_asf(asf)
    unit = amc.angle_unit or asf.angle_unit
    t = amc.num_frames
    for name, k in [("root", len(asf.root_order))] + [(b.name, len(b.dofs)) for b in asf.bones]:
        if k and (name not in amc.values or np.shape(amc.values[name]) != (t, k)):
            raise InputError(source, f"the motion has no ({t}, {k}) values for bone {name!r} "
                             f"of {asf.source}")

    rot = np.empty((t, skeleton.num_joints, 3, 3))
    pos = np.broadcast_to(skeleton.offsets_m, (t, skeleton.num_joints, 3)).copy()

    root = np.asarray(amc.values["root"], dtype=float)
    col = {c: i for i, c in enumerate(asf.root_order)}
    rot_cols = [col[c] for c in asf.root_order if c.startswith("R")]
    rot_axes = "".join(c[1] for c in asf.root_order if c.startswith("R"))
    c_root = _axis_matrix(np.radians(asf.root_orientation), asf.root_axis_order)
    m_root = _axis_matrix(_radians(root[:, rot_cols], unit), rot_axes)
    rot[:, 0] = c_root @ m_root @ c_root.T
    trans = root[:, [col["TX"], col["TY"], col["TZ"]]]
    pos[:, 0] = (trans + asf.root_position) * asf.unit_m

    for i, b in enumerate(asf.bones):
        if not b.dofs:
            rot[:, i + 1] = np.eye(3)
            continue
        c = _axis_matrix(np.radians(b.axis_deg), b.axis_order)
        m = _axis_matrix(_radians(np.asarray(amc.values[b.name], dtype=float), unit),
                         "".join(d[1].upper() for d in b.dofs))
        rot[:, i + 1] = c @ m @ c.T
    return Motion(skeleton, rot, pos, rate)


def find_asf_for_amc(amc_path) -> Path:
    """The one ``*.asf`` beside an AMC whose name is the AMC name's subject prefix
    (``cmu_131_09.amc`` -> ``cmu_131.asf``, ``hdm05_bd_walk_001.amc`` -> ``hdm05_bd.asf``)."""
    amc_path = Path(amc_path)
    folder = amc_path.parent
    stem = amc_path.stem
    try:
        candidates = sorted(p for p in folder.iterdir()
                            if p.suffix.lower() == ".asf" and p.is_file()
                            and (stem == p.stem or stem.startswith(p.stem + "_")))
    except OSError as exc:
        raise InputError(amc_path, f"cannot list {folder} to find its ASF: "
                         f"{exc.strerror or exc}") from None
    if not candidates:
        raise InputError(amc_path, f"no ASF skeleton named like a prefix of {stem!r} in "
                         f"{folder} (e.g. cmu_131.asf for cmu_131_09.amc); pass the ASF "
                         f"explicitly")
    if len(candidates) > 1:
        raise InputError(amc_path, f"several ASF skeletons could belong to it: "
                         f"{', '.join(p.name for p in candidates)}; pass the ASF explicitly")
    return candidates[0]


def load_asf_amc_motion(amc_path, asf_path=None, fps: float = 120.0) -> Motion:
    """Read an AMC and its ASF (found by `find_asf_for_amc` when not given) as a `Motion`."""
    asf = read_asf(find_asf_for_amc(amc_path) if asf_path is None else asf_path)
    return motion_from_asf_amc(asf, read_amc(amc_path, asf), fps)


# --- BVH -------------------------------------------------------------------------------------

def bvh_template_from_asf(asf: AsfSkeleton, fps: float = 120.0):
    """A `runtime.formats.bvh.BvhFile` with no frames, laid out like the shared cmu31 BVHs:
    the root has ``Xposition Yposition Zposition Zrotation Yrotation Xrotation``, every other
    joint (bones without dofs too) ``Zrotation Yrotation Xrotation``; OFFSETs and End Sites in
    ASF units with the true ASF bone geometry (`skeleton_from_asf`); the root's OFFSET is the
    ASF root ``position`` (its position channels replace it). Use it with
    `runtime.formats.bvh.bvh_from_motion` and ``unit_m = asf.unit_m``."""
    from runtime.formats.bvh import BvhFile, BvhJoint

    names, parents, offsets, ends = _geometry(asf)
    try:
        joints = [BvhJoint(name, int(parent), offset,
                           _BVH_ROOT_CHANNELS if parent < 0 else _BVH_JOINT_CHANNELS,
                           None if np.isnan(end).any() else end)
                  for name, parent, offset, end in zip(names, parents, offsets, ends)]
        return BvhFile(tuple(joints), 1.0 / fps,
                       np.zeros((0, sum(len(j.channels) for j in joints))))
    except (ValueError, ZeroDivisionError, TypeError) as exc:
        raise InputError(asf.source, f"cannot be written as BVH: {exc}") from None


def bvh_from_asf_amc(asf: AsfSkeleton, amc: AmcMotion, fps: float = 120.0):
    """The AMC motion as a `runtime.formats.bvh.BvhFile` on `bvh_template_from_asf`, in ASF
    units and degrees: what ``pantomap convert IN.amc --asf SKEL.asf --out OUT.bvh`` writes."""
    from runtime.formats.bvh import bvh_from_motion

    return bvh_from_motion(motion_from_asf_amc(asf, amc, fps), bvh_template_from_asf(asf, fps),
                           asf.unit_m)

