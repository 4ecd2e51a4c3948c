"""BVH (Biovision hierarchy) motion files: read, write, and convert to and from `Motion`.

One name for the three parts: the file's content and its writing
(`runtime.formats.bvh_file`), the parser (`runtime.formats.bvh_parse`) and the conversion to
the project's convention (`runtime.formats.bvh_motion`), each with its own docstring.
"""

from runtime.formats.bvh_file import BvhFile, BvhJoint, format_bvh, write_bvh
from runtime.formats.bvh_motion import (CANDIDATE_UNITS_M, TYPICAL_HEIGHT_M, bvh_from_motion,
                                        frame_rate, infer_unit_m, load_bvh_motion,
                                        motion_from_bvh, skeleton_from_bvh)
from runtime.formats.bvh_parse import MAX_FRAME_TIME_S, parse_bvh, read_bvh

__all__ = ["BvhJoint", "BvhFile", "parse_bvh", "read_bvh", "format_bvh", "write_bvh",
           "infer_unit_m", "frame_rate", "skeleton_from_bvh", "motion_from_bvh",
           "bvh_from_motion", "load_bvh_motion", "CANDIDATE_UNITS_M", "TYPICAL_HEIGHT_M",
           "MAX_FRAME_TIME_S"]
