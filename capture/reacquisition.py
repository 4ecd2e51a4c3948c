"""Markers found again: a lost marker takes a point only where the body's prediction decides.

A marker seen in the last frame is tracked: its constant-velocity prediction is good to a
centimetre or two. A marker lost for a while is predicted by the body alone, and that is
good to 10-40 cm for a lost limb (measured on `bench.cameras.bench_labelling`'s side-on walks, the
wrist and hand markers after a merge), against 5-10 cm between the markers of a hand or a
wrist. Nearest-prediction assignment there gives a lost marker its lost neighbour's point, and
the labels then follow each other. Two rules replace it (`reacquire`), and a third
takes what they leave (`eliminated_points`):

* **Shape.** Lost markers that are neighbours (`capture.labelling`: within
  ``neighbour_radius_m`` of each other in the rest pose, so on one limb) are matched as a
  group: the group's predicted markers are shifted rigidly onto the free points, every
  translation that puts one of its markers on a point within that marker's search distance
  tried and refined once (to the mean residual of its matches), and the shift matching most
  markers within ``fit_m`` wins (least squared residual on a tie). The body's error for a
  lost limb is mostly where the limb is, not its shape, so the shift takes it out. A group
  needs ``min_shape_markers`` matched markers (two) for the shape to say anything.
* **Uncontested.** The markers left (alone, or in a group that matched fewer) take the
  nearest free point within their search distance, by optimal assignment, except a point
  that two of them could both take: it goes to one only when that one is ``contest_ratio``
  times nearer than every other (a quarter), else to neither (a guess between two markers is
  how a swap starts). A marker withheld so is found in a later frame.
* **Elimination.** The body's prediction of a lost limb can be 40-50 cm off (a hand the
  solver left behind), far beyond any search distance, while its point lies free. The
  distances the labelled markers keep decide it instead: a marker can be a free point only
  where the point keeps the marker's distance bounds to every labelled marker
  (`capture.distance_bounds.marker_distance_bounds`: a bone's fixed distance, a joint's
  range, and for any two markers no farther apart than the chain of bones between them). A
  lost marker takes a free point when it can be that point and no other free point, and no
  other unlabelled marker (lost, or missed in this frame alone) can be that point. A hand by
  the hips could be a foot too, and is left; a point by the ground 1.4 m below the head can
  be no hand.

Measured (BENCHMARKS.md, issue 19, session 15), labels right / present of the clean takes of
`bench.cameras.bench_labelling` (held-out walks, side-on; the frames after the bootstrap, of
the takes whose bootstrap succeeded, which the benchmark scored then), six and dense
markers: nearest prediction 98.69 / 97.1 and 98.78 / 95.3 %; both rules, the body's prediction
alone for lost markers, ``fit_m`` 3 cm, ``contest_ratio`` 0.25, 99.34 / 96.9 and 99.28 / 95.8 %.
Dense, without the shape rule 98.29 / 86.9 %; without the contest rule 98.64 / 94.2 %; the
labeller's own prediction beside the body's for lost markers, six 98.97 %.
* ``fit_m`` (`LabellerSettings.shape_fit_m`; contest ratio 0 then) swept 2, 3, 5, 8, 12 cm:
  dense 99.03 / 93.7, 99.10 / 95.3, 99.40 / 97.3, 98.85 / 96.2, 99.08 / 97.5 %, the last
  with the jittered dense takes collapsing (60.8 %). On the bundled walk
  (`tests/test_labelling_merges.py`, dense, labels right) 2, 3, 4, 5 and 8 cm give 99.56,
  99.74, 99.39, 98.95 and 99.66 %. 3 cm is the value that holds 99 % on both; 5 cm is best
  on the held-out walks.
* ``contest_ratio`` (`LabellerSettings.contest_ratio`) swept 0, 0.1, 0.25, 0.35, 0.5 and 1
  (no contest): side-on dense 99.10 / 95.3, 99.18 / 95.6, 99.28 / 95.8, 99.07 / 94.8, 99.16 /
  95.2, 98.64 / 94.2 %; front-on (`bench.cameras.bench_capture --segments 8`, damaged images, with
  the solver) recall 79.5, 82.0, 82.9, 82.9, 83.1, 83.2 % and joint error 1.43, 1.32, 1.23,
  1.24, 1.17, 1.15 cm. A contest decided at 0 costs the front view its labels; a quarter
  keeps the side-on gain and most of them. The old code gave that front view 83.4 % and
  0.87 cm: the joint error there is the change's cost, its cause not found (BENCHMARKS.md).
* Elimination (BENCHMARKS.md, issue 19, session 17; the chains' reach in the bounds before and
  after), labels right / present: six clean 99.77 / 96.3 -> 99.77 / 96.4 %, six jittered
  99.75 / 89.8 -> 99.72 / 92.1 %, dense clean 99.25 / 94.8 -> 99.36 / 96.4 %, dense
  jittered 92.41 / 81.7 -> 92.23 / 82.2 %; front-on damaged with the solver, labels right
  99.83 -> 99.72 %, recall 82.75 -> 82.94 %, joint error 1.26 -> 1.23 cm (its random ghost
  spots are sometimes the one point a lost marker can be).

Pure functions over arrays, metres in the points' frame.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from capture.point_distances import squared_distances

__all__ = ["reacquire", "shape_matches", "uncontested_points", "eliminated_points"]

_FORBIDDEN = 1e6


def reacquire(expected_world_m: np.ndarray, points_world_m: np.ndarray,
              point_of_marker: np.ndarray, lost: np.ndarray, neighbours: np.ndarray,
              search_m: np.ndarray, fit_m: float, contest_ratio: float = 0.0,
              min_shape_markers: int = 2) -> np.ndarray:
    """Labels (M,) int (point row or -1): ``point_of_marker`` with the ``lost`` markers it
    leaves unlabelled given free points by `shape_matches`, then `uncontested_points`
    (module docstring).

    expected_world_m : (M, 3) the body's predicted markers, NaN where none
    points_world_m : (P, 3); point_of_marker : (M,) the labels so far (the tracked markers')
    lost : (M,) bool; neighbours : (M, M) bool, the markers that form groups
    search_m : (M,) the farthest a lost marker's point may lie from its prediction
    fit_m : a grouped marker's point within this of the group's shifted prediction
    contest_ratio : a point two lost markers could take goes to one this many times nearer
        than the other (0: to neither)
    """
    of = shape_matches(expected_world_m, points_world_m, point_of_marker, lost, neighbours,
                       search_m, fit_m, min_shape_markers)
    return uncontested_points(expected_world_m, points_world_m, of, lost, search_m,
                              contest_ratio)


def _waiting(expected: np.ndarray, of: np.ndarray, lost: np.ndarray) -> np.ndarray:
    """The lost markers with a prediction and no point yet."""
    return np.flatnonzero(lost & (of < 0) & ~np.isnan(expected).any(axis=1))


def _free_points(of: np.ndarray, count: int) -> np.ndarray:
    taken = np.zeros(count, dtype=bool)
    taken[of[of >= 0]] = True
    return np.flatnonzero(~taken)


def _groups(members: np.ndarray, neighbours: np.ndarray) -> list[np.ndarray]:
    """The connected components of ``members`` under ``neighbours`` (M, M), each sorted."""
    linked = np.asarray(neighbours, dtype=bool)[np.ix_(members, members)]
    label = np.full(len(members), -1)
    for start in range(len(members)):
        if label[start] >= 0:
            continue
        label[start] = start
        stack = [start]
        while stack:
            k = stack.pop()
            for n in np.flatnonzero(linked[k] & (label < 0)):
                label[n] = start
                stack.append(int(n))
    return [members[label == c] for c in np.unique(label)]


def _fit(shifted: np.ndarray, points: np.ndarray, fit_m: float
         ) -> tuple[np.ndarray, np.ndarray, float]:
    """Optimal assignment of ``points`` to ``shifted`` within ``fit_m``: marker rows, point
    rows, and the sum of their squared distances."""
    d2 = squared_distances(shifted, points)
    ok = d2 <= fit_m ** 2
    rows, cols = linear_sum_assignment(np.where(ok, d2, _FORBIDDEN))
    keep = ok[rows, cols]
    rows, cols = rows[keep], cols[keep]
    return rows, cols, float(np.sum(d2[rows, cols]))


def _best_shift(expected: np.ndarray, points: np.ndarray, search_m: np.ndarray,
                fit_m: float, min_markers: int) -> tuple[np.ndarray, np.ndarray]:
    """One group's best rigid shift onto ``points`` (module docstring): its marker rows and
    point rows. Shifts that put fewer than ``min_markers`` markers near a point are not tried
    (one marker on its point is all they match, and a refinement cannot move them)."""
    best_key, best = None, (np.zeros(0, dtype=np.int64),) * 2
    markers, chosen = np.nonzero(squared_distances(expected, points) <= search_m[:, None] ** 2)
    shifts = points[chosen] - expected[markers]                              # (H, 3)
    moved = expected[None] + shifts[:, None]                                 # (H, G, 3)
    near = np.sum((moved[:, :, None] - points[None, None]) ** 2, axis=3) <= fit_m ** 2
    enough = np.minimum(near.any(axis=2).sum(axis=1), near.any(axis=1).sum(axis=1))
    for shift in shifts[enough >= min_markers]:
        rows, cols, _ = _fit(expected + shift, points, fit_m)
        shift = shift + np.mean(points[cols] - expected[rows] - shift, axis=0)
        rows, cols, residual = _fit(expected + shift, points, fit_m)
        key = (-len(rows), residual)
        if best_key is None or key < best_key:
            best_key, best = key, (rows, cols)
    return best


def shape_matches(expected_world_m: np.ndarray, points_world_m: np.ndarray,
                  point_of_marker: np.ndarray, lost: np.ndarray, neighbours: np.ndarray,
                  search_m: np.ndarray, fit_m: float, min_shape_markers: int = 2
                  ) -> np.ndarray:
    """Labels (M,): ``point_of_marker`` with each group of lost neighbours that matches at
    least ``min_shape_markers`` of its markers by a rigid shift given those points (the
    shape rule of the module docstring; arguments as `reacquire`'s)."""
    of = np.array(point_of_marker, dtype=np.int64)
    expected = np.asarray(expected_world_m, dtype=float)
    points = np.asarray(points_world_m, dtype=float).reshape(-1, 3)
    search = np.broadcast_to(np.asarray(search_m, dtype=float), of.shape)
    for group in _groups(_waiting(expected, of, lost), neighbours):
        free = _free_points(of, len(points))
        if len(group) < min_shape_markers or len(free) < min_shape_markers:
            continue
        rows, cols = _best_shift(expected[group], points[free], search[group], fit_m,
                                 min_shape_markers)
        if len(rows) >= min_shape_markers:
            of[group[rows]] = free[cols]
    return of


def uncontested_points(expected_world_m: np.ndarray, points_world_m: np.ndarray,
                       point_of_marker: np.ndarray, lost: np.ndarray, search_m: np.ndarray,
                       contest_ratio: float = 0.0) -> np.ndarray:
    """Labels (M,): ``point_of_marker`` with the lost markers still unlabelled given the
    nearest free point within their search distance by optimal assignment; a point within
    the search distance of two of them goes only to one ``contest_ratio`` times nearer than
    every other, else to none (the contest rule of the module docstring)."""
    of = np.array(point_of_marker, dtype=np.int64)
    expected = np.asarray(expected_world_m, dtype=float)
    points = np.asarray(points_world_m, dtype=float).reshape(-1, 3)
    waiting = _waiting(expected, of, lost)
    free = _free_points(of, len(points))
    if not len(waiting) or not len(free):
        return of
    search = np.broadcast_to(np.asarray(search_m, dtype=float), of.shape)[waiting]
    d2 = squared_distances(expected[waiting], points[free])
    within = d2 <= search[:, None] ** 2
    claims = np.where(within, d2, np.inf)                                   # (W, F)
    nearest = claims.min(axis=0)
    runner_up = (np.partition(claims, 1, axis=0)[1] if len(claims) > 1
                 else np.full(len(free), np.inf))
    contested = within.sum(axis=0) > 1                      # so runner_up is finite there
    decided = nearest < contest_ratio ** 2 * np.where(contested, runner_up, 0.0)
    within &= ~contested[None] | (decided[None] & (claims == nearest[None]))
    rows, cols = linear_sum_assignment(np.where(within, d2, _FORBIDDEN))
    keep = within[rows, cols]
    of[waiting[rows[keep]]] = free[cols[keep]]
    return of


def eliminated_points(points_world_m: np.ndarray, point_of_marker: np.ndarray,
                      lost: np.ndarray, bounds_m: np.ndarray, tolerance_m: float
                      ) -> np.ndarray:
    """Labels (M,): ``point_of_marker`` with each ``lost`` marker still unlabelled given the
    one free point that it alone can be (the elimination rule of the module docstring). A
    marker can be a point that keeps its distance bounds (M, M, 2) to every labelled marker
    within ``tolerance_m``; its rivals are every unlabelled marker, lost or missed in this
    frame only (whose own gate refused the point), and the other free points."""
    of = np.array(point_of_marker, dtype=np.int64)
    points = np.asarray(points_world_m, dtype=float).reshape(-1, 3)
    waiting = np.flatnonzero(of < 0)
    free = _free_points(of, len(points))
    labelled = np.flatnonzero(of >= 0)
    if not np.any(lost[waiting]) or not len(free) or not len(labelled):
        return of
    d = np.sqrt(squared_distances(points[free], points[of[labelled]]))          # (F, L)
    b = bounds_m[np.ix_(waiting, labelled)]                                       # (W, L, 2)
    with np.errstate(invalid="ignore"):
        keeps = ((d[None] >= b[..., 0][:, None] - tolerance_m)
                 & (d[None] <= b[..., 1][:, None] + tolerance_m))                 # (W, F, L)
    checked = ~np.isnan(b[..., 0])[:, None]                                       # (W, 1, L)
    feasible = np.all(keeps | ~checked, axis=2) & checked.any(axis=2)             # (W, F)
    alone = (feasible & (feasible.sum(axis=0) == 1)[None] & (feasible.sum(axis=1) == 1)[:, None]
             & lost[waiting][:, None])
    rows, cols = np.nonzero(alone)
    of[waiting[rows]] = free[cols]
    return of
