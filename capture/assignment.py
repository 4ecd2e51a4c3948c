"""One frame's labels: the points assigned to the predicted markers, the rigid groups' orders
repaired, and the labels that break the distance bounds barred and assigned again.

Rigid groups. Markers on one bone keep their distances. Where the caller gives such groups
(`rigid_groups_from_joints`), each frame's labels within a group of three or more labelled
markers are permuted to the order whose distances best match the rest pose's
(`repair_rigid_groups`), so a swap inside a foot or the head band, which tracking alone would
carry on for ever, is undone. (Two markers alone cannot be told apart this way.)

The distance bounds are `capture.distance_bounds`'s; `assign_consistent` uses them
(`capture.labelling` has the whole story).
"""

from __future__ import annotations

import functools
import itertools

import numpy as np
from scipy.optimize import linear_sum_assignment

from capture.distance_bounds import inconsistent_markers
from capture.point_distances import squared_distances

__all__ = ["assign", "rigid_groups_from_joints", "repair_rigid_groups", "labelled_positions",
           "assign_consistent"]

_FORBIDDEN = 1e6


def assign(expected_world_m: np.ndarray, points_world_m: np.ndarray, gates_m: np.ndarray,
           barred: np.ndarray | None = None) -> np.ndarray:
    """Optimal one-to-one assignment of points to expected marker positions.

    expected_world_m : (M, 3), NaN rows take no point, or (A, M, 3): A alternative
        predictions per marker, a point's distance to a marker being the least over them
    points_world_m : (P, 3); gates_m : (M,) largest distance accepted per marker
    barred : (M, P) bool, pairs never made, or None
    Minimises the sum of squared distances (`scipy.optimize.linear_sum_assignment`) over
    pairs within their gate; returns (M,) int, the point of each marker or -1.
    """
    expected = np.asarray(expected_world_m, dtype=float)
    expected = expected[None] if expected.ndim == 2 else expected
    points = np.asarray(points_world_m, dtype=float).reshape(-1, 3)
    m = expected.shape[1]
    out = np.full(m, -1, dtype=np.int64)
    usable = ~np.isnan(expected).any(axis=2).all(axis=0)
    if not usable.any() or len(points) == 0:
        return out
    d2 = np.fmin.reduce([squared_distances(e[usable], points) for e in expected])
    d2 = np.where(np.isnan(d2), np.inf, d2)
    gates = np.broadcast_to(np.asarray(gates_m, dtype=float), (m,))[usable]
    allowed = d2 <= gates[:, None] ** 2
    if barred is not None:
        allowed &= ~np.asarray(barred, dtype=bool)[usable]
    cost = np.where(allowed, d2, _FORBIDDEN)
    rows, cols = linear_sum_assignment(cost)
    ok = allowed[rows, cols]
    out[np.flatnonzero(usable)[rows[ok]]] = cols[ok]
    return out


def rigid_groups_from_joints(marker_joints) -> tuple[np.ndarray, ...]:
    """Groups (marker indices) of three or more markers riding on the same joint."""
    joints = np.asarray(marker_joints)
    groups = (np.flatnonzero(joints == j) for j in np.unique(joints))
    return tuple(g for g in groups if len(g) >= 3)


def repair_rigid_groups(point_of_marker: np.ndarray, points_world_m: np.ndarray,
                        rest_world_m: np.ndarray, groups, min_gain_m: float = 0.01
                        ) -> np.ndarray:
    """Labels (M,) int (point row or -1) with each rigid group's labelled markers (at least
    three, at most six) permuted to the order whose pairwise distances best match the rest
    pose's (least squares); applied only when it lowers the RMS distance error by
    ``min_gain_m`` and more than halves it."""
    out = np.array(point_of_marker, dtype=np.int64)
    for group in map(np.asarray, groups):
        labelled = group[out[group] >= 0]
        if not 3 <= len(labelled) <= 6:
            continue
        perms, first, second = _permuted_pairs(len(labelled))
        pts = points_world_m[out[labelled]]
        rest = rest_world_m[labelled]
        rest_d = np.sqrt(squared_distances(rest, rest))[first[0], second[0]]
        point_d = np.sqrt(squared_distances(pts, pts))
        d = point_d[first, second]                          # (perms, pairs)
        rms = np.sqrt(np.mean((d - rest_d) ** 2, axis=1))   # perms[0] is the identity
        best = int(np.argmin(rms))
        if rms[0] - rms[best] > min_gain_m and rms[best] < 0.5 * rms[0]:
            out[labelled] = out[labelled][perms[best]]
    return out


@functools.lru_cache(maxsize=None)
def _permuted_pairs(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The n! permutations of n markers (identity first), (n!, n), and for each the markers
    of the pairs (i < j) it puts in their places, (n!, n (n - 1) / 2) twice."""
    perms = np.array(list(itertools.permutations(range(n))))
    upper = np.triu_indices(n, 1)
    out = (perms, perms[:, upper[0]], perms[:, upper[1]])
    for a in out:
        a.setflags(write=False)
    return out


def labelled_positions(point_of_marker: np.ndarray, points_world_m: np.ndarray
                        ) -> np.ndarray:
    """(M, 3) the point of each marker (rows of ``points_world_m``), NaN where it has none."""
    positions = np.full((len(point_of_marker), 3), np.nan)
    found = point_of_marker >= 0
    positions[found] = points_world_m[point_of_marker[found]]
    return positions


def assign_consistent(expected_world_m: np.ndarray, points_world_m: np.ndarray,
                      gates_m: np.ndarray, rest_world_m: np.ndarray, rigid_groups=(),
                      distance_bounds_m: np.ndarray | None = None, tolerance_m: float = 0.01,
                      passes: int = 2) -> np.ndarray:
    """Labels (M,) int (point row or -1) of one frame: `assign` (expected, points and gates as
    there), `repair_rigid_groups` (rest pose and groups as there), then, with distance bounds
    (M, M, 2), the markers `inconsistent_markers` names are barred from their points and the
    assignment solved again, ``passes`` assignments at most; those still inconsistent after
    the last are left -1 (module docstring)."""
    barred = np.zeros((np.shape(expected_world_m)[-2], len(points_world_m)), dtype=bool)
    for _ in range(passes):
        of = assign(expected_world_m, points_world_m, gates_m, barred)
        of = repair_rigid_groups(of, points_world_m, rest_world_m, rigid_groups)
        if distance_bounds_m is None:
            return of
        drop = inconsistent_markers(labelled_positions(of, points_world_m),
                                    distance_bounds_m, tolerance_m)
        if not drop.any():
            return of
        barred[np.flatnonzero(drop), of[drop]] = True
    of[drop] = -1
    return of
