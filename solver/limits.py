"""The physical ranges every value read from the user must lie in, declared once.

Far wider than any real take, so that nothing real is refused, and far narrower than a
corrupt or absurd file (a marker offset of 1e308, markers 1e35 m away, a camera 3.4e38 m
off, a take at 1e300 fps), which is refused where it is read, with the file named.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_MARKER_OFFSET_M", "MAX_POSITION_M", "MAX_CAMERA_DISTANCE_M", "MAX_FPS",
           "MAX_BONE_M", "beyond"]

#: A marker's offset from its joint: a real one is within 0.3 m.
MAX_MARKER_OFFSET_M = 2.0
#: Any position in a capture's world (markers, roots): a stage is tens of metres across.
MAX_POSITION_M = 10_000.0
#: A camera's distance from the world's origin.
MAX_CAMERA_DISTANCE_M = 1_000.0
#: A recording's frame rate: motion capture runs at 30-2000 Hz.
MAX_FPS = 100_000.0
#: A bone (a joint's offset from its parent) or an end site.
MAX_BONE_M = 100.0


def beyond(values, limit: float) -> bool:
    """Any finite value of ``values`` larger in magnitude than ``limit`` (NaN are not
    counted: they mean missing)."""
    a = np.abs(np.asarray(values, dtype=float))
    return bool(np.any(a[np.isfinite(a)] > limit))
