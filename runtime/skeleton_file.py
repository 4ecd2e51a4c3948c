"""`--skeleton SKEL.bvh|.asf`: the performer's skeleton, and the BVH layout output is
written in (same joint names, offsets and channel order as the given file)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from runtime.formats.asf_amc import bvh_template_from_asf, read_asf, skeleton_from_asf
from runtime.formats.bvh import BvhFile, infer_unit_m, read_bvh, skeleton_from_bvh
from solver.errors import InputError
from solver.skeleton import Skeleton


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
