"""`--skeleton SKEL.bvh|.asf`: the performer's skeleton, and the BVH layout output is
written in (same joint names, offsets and channel order as the given file)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dataclasses import replace

from runtime.formats.asf_amc import bvh_template_from_asf, read_asf, skeleton_from_asf
from runtime.formats.bvh import (BvhFile, bvh_from_motion, infer_unit_m, read_bvh,
                                 skeleton_from_bvh)
from solver.errors import InputError
from solver.skeleton import Motion, Skeleton


def load_skeleton(path: Path) -> tuple[Skeleton, BvhFile, float]:
    """The skeleton (metres), an empty BVH template laid out like the file, and the file's
    metres per length unit."""
    suffix = Path(path).suffix.lower()
    if suffix == ".bvh":
        bvh = read_bvh(path)
        unit = infer_unit_m(bvh)
        template = BvhFile(bvh.joints, bvh.frame_time_s, np.zeros((0, bvh.num_channels)))
        return skeleton_from_bvh(bvh, unit), template, unit
    if suffix == ".asf":
        asf = read_asf(path)
        return skeleton_from_asf(asf), bvh_template_from_asf(asf), asf.unit_m
    raise InputError(path, "a skeleton is a .bvh or .asf file")


def skeleton_bvh(skeleton: Skeleton, template: BvhFile, unit_m: float) -> BvhFile:
    """A BVH of ``skeleton`` (a performer's, fitted from the one ``template`` was loaded with:
    same joints) laid out like ``template`` in its unit, one frame of the rest pose: what
    ``--skeleton`` reads back as ``skeleton``."""
    joints = tuple(replace(joint, offset=offset / unit_m)
                   for joint, offset in zip(template.joints, skeleton.offsets_m))
    rest = Motion(skeleton, np.broadcast_to(np.eye(3), (1, skeleton.num_joints, 3, 3)),
                  skeleton.offsets_m[None], 1.0 / template.frame_time_s)
    return bvh_from_motion(rest, replace(template, joints=joints), unit_m)
