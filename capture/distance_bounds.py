"""The distances a marker set's markers keep in any pose, and the labels that break them.

Distance bounds. Where the caller gives them (`marker_distance_bounds`: two markers on one bone
are a fixed distance apart, a marker on a bone and one on its child bone within the range any
rotation of the child allows, and any other two no farther apart than the chain of bones
between them, stretched straight: `marker_reach_m`), the labelled markers are checked against
them, within
``pair_tolerance_m`` (`inconsistent_markers`): a marker that took a neighbour's point (its own
occluded) breaks the distances to the markers around it. The markers breaking the most bounds,
and among those the ones fewest bounds support, are dropped; their pairs are barred and the
assignment is solved again, so the marker whose point it was can claim it
(``consistency_passes`` assignments in all); what is still inconsistent after the last is left
NaN (a wrong label costs the solver more than a missing one). Errors are rare on a marker that
was right in the last frame (0.03 % of those labels on the benchmark's damaged images, against
13 % of the markers found again after being lost); they start where a lost marker is found
again, and without this check they carry on, the labeller's and the solver's predictions
following them.

Bounds calibrated at the bootstrap. The bounds come from the marker set's offsets, and a
performer never wears the markers exactly there: 1 cm off per axis breaks many bounds by more
than the tolerance. So when tracking starts, the bounds are measured against the bootstrap
(`calibrated_bounds`): two markers on one bone keep the distance they had in the rest-pose
frames (their median); a pair across a joint keeps its range, widened at both ends by how far
its rest-pose distance was from the marker set's. Pairs not seen at the bootstrap keep the
marker set's bounds. (Repairing the rigid groups against the shapes seen at the bootstrap, too,
was tried and did not help.)
"""

from __future__ import annotations

import numpy as np

from capture.point_distances import squared_distances
from capture.rest_pose_fit import rest_pose, rest_pose_markers
from solver.kinematics import ancestor_mask

__all__ = ["distance_bounds_from_joints", "marker_distance_bounds", "marker_reach_m",
           "calibrated_bounds", "inconsistent_markers"]


def distance_bounds_from_joints(rest_world_m: np.ndarray, marker_joints) -> np.ndarray:
    """(M, M, 2) least and greatest distance, metres, of two markers on the same joint (both
    their rest-pose distance), NaN for every other pair and on the diagonal."""
    rest = np.asarray(rest_world_m, dtype=float)
    joints = np.asarray(marker_joints)
    same = (joints[:, None] == joints[None]) & ~np.eye(len(joints), dtype=bool)
    d = np.sqrt(squared_distances(rest, rest))
    return np.where(same[..., None], d[..., None], np.nan).repeat(2, axis=2)


def marker_distance_bounds(skeleton, marker_set) -> np.ndarray:
    """(M, M, 2) least and greatest distance, metres, of two markers in any pose: on the same
    joint, their rest-pose distance; on a joint and on its child, the marker on the parent is a
    fixed distance r from the child joint's centre and the other one a fixed distance c from
    it, so ``|r - c|`` to ``r + c``; any other pair, 0 to their reach (`marker_reach_m`); NaN
    on the diagonal. Measured (BENCHMARKS.md, issue 19, session 17): the reach's bounds take
    six clean markers side-on from 99.25 to 99.77 % labels right, and leave the front view's
    labels as they were."""
    _, joints_world = rest_pose(skeleton)
    rest = rest_pose_markers(skeleton, marker_set)
    joints = np.asarray(marker_set.joints)
    parents = np.asarray(skeleton.parents)
    out = distance_bounds_from_joints(rest, joints)
    child = parents[joints][None, :] == joints[:, None]        # [a, b]: b's joint a child of a's
    a, b = np.nonzero(child)
    centre = joints_world[joints[b]]
    r = np.linalg.norm(rest[a] - centre, axis=1)
    c = np.linalg.norm(rest[b] - centre, axis=1)
    bounds = np.stack([np.abs(r - c), r + c], axis=1)
    out[a, b] = bounds
    out[b, a] = bounds
    reach = marker_reach_m(skeleton, marker_set)
    free = np.isnan(out[..., 0]) & ~np.eye(len(joints), dtype=bool)
    out[free, 0] = 0.0
    out[free, 1] = reach[free]
    return out


def marker_reach_m(skeleton, marker_set) -> np.ndarray:
    """(M, M) the farthest two markers can be apart in any pose, metres: each marker's
    distance to its joint's centre plus the bones' lengths along the tree between the two
    joints (the triangle inequality along the chain); on one joint their rest distance."""
    _, joints_world = rest_pose(skeleton)
    rest = rest_pose_markers(skeleton, marker_set)
    joints = np.asarray(marker_set.joints)
    parents = np.asarray(skeleton.parents)
    bone_m = np.linalg.norm(np.asarray(skeleton.offsets_m, dtype=float), axis=1)
    # the bones between two joints: those above one of them and not the other
    above = ancestor_mask(parents)[joints]                                  # (M, J)
    path = (above[:, None, :] ^ above[None, :, :]) @ bone_m
    arm = np.linalg.norm(rest - joints_world[joints], axis=1)
    reach = arm[:, None] + path + arm[None]
    same = joints[:, None] == joints[None]
    return np.where(same, np.sqrt(squared_distances(rest, rest)), reach)


def calibrated_bounds(bounds_m: np.ndarray, rest_world_m: np.ndarray,
                      observed_rest_m: np.ndarray) -> np.ndarray:
    """The distance bounds (M, M, 2) measured against rest-pose frames of the performer.

    bounds_m : the marker set's bounds (`marker_distance_bounds`); NaN pairs are not checked
    rest_world_m : (M, 3) the marker set's rest-pose markers
    observed_rest_m : (F, M, 3) the labelled markers of F rest-pose frames, NaN where unseen
    A pair with a fixed distance (lower = upper bound: one bone) takes its median observed
    distance; a pair with a range is widened at both ends by the gap between its median
    observed and its marker-set rest distance (the lower end not below 0); a pair seen in no
    frame keeps its bounds.
    """
    observed = np.asarray(observed_rest_m, dtype=float)
    with np.errstate(invalid="ignore"):
        d = np.linalg.norm(observed[:, :, None] - observed[:, None], axis=-1)     # (F, M, M)
    seen = ~np.isnan(d).all(axis=0)
    measured = np.full(d.shape[1:], np.nan)
    measured[seen] = np.nanmedian(d[:, seen], axis=0)
    nominal = np.sqrt(squared_distances(rest_world_m, rest_world_m))
    out = np.array(bounds_m, dtype=float)
    use = seen & ~np.isnan(out[..., 0])
    fixed = use & (out[..., 0] == out[..., 1])
    out[fixed] = measured[fixed][:, None]
    ranged = use & ~fixed
    gap = np.abs(measured - nominal)[ranged]
    out[ranged, 0] = np.maximum(out[ranged, 0] - gap, 0.0)
    out[ranged, 1] = out[ranged, 1] + gap
    return out


def _broken_bounds(positions_world_m: np.ndarray, bounds_m: np.ndarray, tolerance_m: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(M, M) bool pairs of labelled markers (rows of ``positions_world_m`` not NaN) outside
    their bounds by more than ``tolerance_m``, and (M, M) those within them."""
    d = np.sqrt(squared_distances(positions_world_m, positions_world_m))
    checked = ~np.isnan(d) & ~np.isnan(bounds_m[..., 0])
    broken = checked & ((d < bounds_m[..., 0] - tolerance_m) | (d > bounds_m[..., 1] + tolerance_m))
    return broken, checked & ~broken


def inconsistent_markers(positions_world_m: np.ndarray, bounds_m: np.ndarray,
                         tolerance_m: float) -> np.ndarray:
    """(M,) bool: the labelled markers (rows not NaN of (M, 3)) to drop so that every pair left
    keeps its distance bounds (M, M, 2) (`marker_distance_bounds`) within ``tolerance_m``.
    Greedy: the markers breaking the most bounds go first, of those only the ones the fewest
    kept bounds support (all of them on a tie: two markers breaking one bound alone are both
    suspect), until no bound is broken."""
    broken, kept = _broken_bounds(positions_world_m, bounds_m, tolerance_m)
    drop = np.zeros(len(broken), dtype=bool)
    while broken.any():
        count = broken.sum(axis=1)
        worst = count == count.max()
        support = np.where(worst, kept.sum(axis=1), np.iinfo(np.int64).max)
        out = support == support.min()
        drop |= out
        broken[out] = broken[:, out] = False
        kept[out] = kept[:, out] = False
    return drop
