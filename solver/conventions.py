"""Conventions of the whole project, declared once (README, "Conventions"). Each has a test in
tests/test_conventions.py.

World frame
    Right-handed, Y up, metres, seconds. Every file format converts to this at its boundary.
Rotations
    3x3 matrices acting on column vectors (``v_parent = R @ v_child``) and rotation vectors
    (axis * angle, radians) inside. Quaternions are written ``(w, x, y, z)``; SciPy's
    ``(x, y, z, w)`` appears only at the SciPy call, with ``scalar_first=True``.
Euler angles (BVH, ASF)
    An order string such as ``"ZYX"`` lists elementary rotations as they multiply left to right:
    ``R = Rz(a0) @ Ry(a1) @ Rx(a2)`` (intrinsic; the last listed is applied first to a vector).
Time
    Timestamps are integer nanoseconds of a monotonic clock.
Missing data
    NaN, in any array that holds measurements (markers, residuals).
"""

from __future__ import annotations

import numpy as np

#: Unit vector of "up" in the world frame.
WORLD_UP = np.array([0.0, 1.0, 0.0])
#: Index of the up axis in world coordinates.
UP_AXIS_INDEX = 1
#: Nanoseconds per second, for monotonic integer timestamps.
NS_PER_S = 1_000_000_000
#: Frame rate the model is trained at unless the user asks otherwise (paper §3: 120 -> 30 Hz).
DEFAULT_MODEL_FPS = 30.0

#: Length units that motion files use, in metres.
METRES_PER_INCH = 0.0254
#: One ASF length unit with ``:units length 0.45`` is 1/0.45 inch (CMU, HDM05).
METRES_PER_CMU_ASF_UNIT = METRES_PER_INCH / 0.45
METRES_PER_CM = 0.01
METRES_PER_MM = 0.001
