"""Forward kinematics and the Jacobians of points on bones, batched over frames.

Frames: ``rot_local[j]`` maps joint j's frame to its parent's, ``pos_local[j]`` is joint j's
origin in its parent's frame; ``rot_world``/``pos_world`` map joint frames to the world.
"""

from __future__ import annotations

import numpy as np


def forward_kinematics(parents: np.ndarray, rot_local: np.ndarray, pos_local: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Global joint rotations and positions.

    parents : (J,) int, ``-1`` for the root, each parent before its children
    rot_local : (..., J, 3, 3)
    pos_local : (..., J, 3)
    Returns rot_world (..., J, 3, 3) and pos_world (..., J, 3).
    """
    rot_world = np.empty(np.broadcast_shapes(rot_local.shape, pos_local.shape[:-1] + (3, 3)))
    pos_world = np.empty(rot_world.shape[:-1])
    for j, p in enumerate(parents):
        if p < 0:
            rot_world[..., j, :, :] = rot_local[..., j, :, :]
            pos_world[..., j, :] = pos_local[..., j, :]
        else:
            rot_world[..., j, :, :] = rot_world[..., p, :, :] @ rot_local[..., j, :, :]
            pos_world[..., j, :] = pos_world[..., p, :] + np.einsum(
                "...ab,...b->...a", rot_world[..., p, :, :], pos_local[..., j, :])
    return rot_world, pos_world
