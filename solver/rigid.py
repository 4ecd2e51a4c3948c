"""Rigid head motion: align each frame of facial markers to a neutral frame, and put it back.

A face model describes how the face *deforms*; where the head is and which way it looks is
rigid motion that the model must not learn (the prior must not depend on where the performer
stands). Each frame is aligned to a neutral frame (the reference, (P, 3)) by the
least-squares rotation and translation (Kabsch / Umeyama without scale) over a subset of
markers that move little with expression (`solver.point_layout.alignment_indices`: forehead
and nose markers). Solving gives points in the head frame; the per-frame transforms are kept
apart, so the head motion of a capture can be put back with `world_from_head`.

Convention: ``p_world = head2world_rot @ p_head + head2world_t_m`` (row form:
``p_world = p_head @ rot.T + t``).
"""

from __future__ import annotations

import numpy as np

#: Fewest observed alignment markers a frame needs for its rigid transform (3 non-collinear
#: points fix a rotation); frames with fewer get NaN transforms and NaN aligned points.
MIN_ALIGNMENT_POINTS = 3


def kabsch(head_points: np.ndarray, world_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rotation R (3, 3) and translation t (3,) minimising
    ``sum_i |R head_i + t - world_i|^2`` over rows (N, 3) of both (no NaN), det R = +1."""
    ca, cb = head_points.mean(axis=0), world_points.mean(axis=0)
    h = (head_points - ca).T @ (world_points - cb)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rot, cb - rot @ ca


def head_from_world(points_world: np.ndarray, reference: np.ndarray, subset: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Align every frame to the reference.

    points_world : (T, P, 3), NaN = missing marker
    reference : (P, 3) the neutral frame (the head frame's coordinates of every marker)
    subset : indices of the markers used for the fit
    Returns points_head (T, P, 3), head2world_rot (T, 3, 3), head2world_t_m (T, 3); a frame
    with fewer than `MIN_ALIGNMENT_POINTS` observed subset markers is all NaN.
    """
    points_world = np.asarray(points_world, dtype=float)
    t_count = len(points_world)
    rot = np.full((t_count, 3, 3), np.nan)
    trans = np.full((t_count, 3), np.nan)
    for t in range(t_count):
        world = points_world[t, subset]
        ok = np.all(np.isfinite(world), axis=1)
        if ok.sum() >= MIN_ALIGNMENT_POINTS:
            rot[t], trans[t] = kabsch(reference[subset][ok], world[ok])
    head = np.einsum("tba,tpb->tpa", rot, points_world - trans[:, None, :])   # R^T (p - t)
    return head, rot, trans


def world_from_head(points_head: np.ndarray, head2world_rot: np.ndarray,
                    head2world_t_m: np.ndarray) -> np.ndarray:
    """Put the head motion back: (T, P, 3) head-frame points -> world."""
    return np.einsum("tab,tpb->tpa", head2world_rot, points_head) + head2world_t_m[:, None, :]
