"""Shared test fixtures: where the real motion capture lives, and skips where it does not."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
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
