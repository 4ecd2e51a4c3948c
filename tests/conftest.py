"""Shared test fixtures: where the real motion capture lives, and skips where it does not."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
#: The bundled held-out take, the default model, and the six joint-centre markers' joints.
TAKE = REPO_ROOT / "recordings" / "takes" / "cmu_05_01.bvh"
MODEL = REPO_ROOT / "runtime" / "data" / "default_model.npz"
SIX_JOINTS = ("Hips", "Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot")
#: The developers' and CI's copy of the shared data; a user's clone has none.
SHARED_DIR = Path(os.environ.get("PANTOMAP_SHARED", REPO_ROOT.parent / "shared"))
MOCAP_DIR = SHARED_DIR / "mocap"


@pytest.fixture(scope="session")
def mocap_dir() -> Path:
    """``../shared/mocap``; tests that need it skip with a reason where it is absent."""
    if not MOCAP_DIR.is_dir():
        pytest.skip(f"no shared motion-capture data at {MOCAP_DIR} (a user's clone has none)")
    return MOCAP_DIR


@pytest.fixture(scope="module")
def cmu():
    """The bundled take's motion and the CMU 41-marker set on its skeleton."""
    from runtime.formats.bvh import load_bvh_motion
    from runtime.types.marker_set import load_marker_set

    motion, _, _ = load_bvh_motion(TAKE)
    markers = load_marker_set(REPO_ROOT / "recordings" / "markersets" / "cmu41.toml",
                              motion.skeleton)
    return motion, markers


@pytest.fixture(scope="module")
def ctx():
    """One headless (EGL) OpenGL context per test module that draws; its tests skip with the
    reason where none can be made."""
    from viewer import context as viewer_context
    try:
        context = viewer_context.create_context(headless=True)
    except RuntimeError as exc:
        pytest.skip(f"no headless OpenGL context: {exc}")
    yield context
    context.release()


def six_marker_take(frames: int):
    """The bundled take's first ``frames`` frames: the motion, its joints' world positions
    (T, J, 3), the six joint-centre markers' joints (6,) and their tracks (T, 6, 3)."""
    import numpy as np

    from runtime.formats.bvh import load_bvh_motion
    from solver.kinematics import forward_kinematics

    truth = load_bvh_motion(TAKE)[0].frames(0, frames)
    skel = truth.skeleton
    _, pos_w = forward_kinematics(skel.parents, truth.rot_local, truth.pos_local_m)
    joints = np.array([skel.index(n) for n in SIX_JOINTS])
    return truth, pos_w, joints, pos_w[:, joints]
