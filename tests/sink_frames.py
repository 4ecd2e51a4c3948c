"""Solved frames for the sink tests, from a real CMU take (``recordings/takes/cmu_05_01.bvh``)."""

from __future__ import annotations

import functools

import numpy as np

from runtime.formats.bvh import load_bvh_motion
from runtime.types.pose_frame import PoseFrame, SessionInfo
from solver.conventions import NS_PER_S

from conftest import REPO_ROOT

TAKE = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
MARKER_NAMES = ("LFWT", "RFWT", "LANK")


@functools.lru_cache(maxsize=1)
def take():
    """(motion, BVH template, unit_m) of the take, loaded once."""
    return load_bvh_motion(TAKE)


def session(fps: float | None = None) -> SessionInfo:
    motion = take()[0]
    return SessionInfo(motion.skeleton, MARKER_NAMES, fps or motion.fps)


def frame_at(k: int, fps: float = 30.0, motion=None) -> PoseFrame:
    """Frame k of the take (cycled), time stamped ``k / fps`` s; markers are three made-up
    points that move with k."""
    motion = motion or take()[0]
    i = k % motion.num_frames
    markers = np.array([[0.1, 0.9, 0.0], [-0.1, 0.9, 0.0], [0.1, 0.1, 0.05]]) + 0.01 * k
    return PoseFrame(k, round(k * NS_PER_S / fps), motion.rot_local[i], motion.pos_local_m[i],
                     markers, markers + 0.001)
