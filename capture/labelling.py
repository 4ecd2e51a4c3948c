"""Labelling unlabelled 3D points to the marker set, frame after frame.

Bootstrap. For the first `LabellerSettings.bootstrap_s` of a take the performer stands in the
skeleton's rest pose (T-pose). The rest pose's markers (`capture.rest_pose_fit.rest_pose_markers`) are placed
on the observed cloud by a rigid fit with a rotation about the world's up axis only (the performer
stands upright; `align_rest_pose`: a search over headings, each refined by a few trimmed ICP
steps), and the markers are assigned to the points by optimal assignment with a gating
distance. Every bootstrap frame refines the previous fit.

Tracking. Afterwards each marker is predicted at the new frame's time and the points are
assigned to the predictions optimally (`assign`: Hungarian on squared distances, pairs
beyond a marker's gate refused). Predictions come from the caller (the live solver's predicted
markers) and from the labeller itself, a point's distance to a marker being the smaller of
the two (a solver that lost a limb must not keep the limb's markers from being found); the
labeller's own: constant velocity for a marker
seen in the last frame; for a marker lost for a while, its last position moved as its
neighbours moved since (the median displacement of the tracked markers within
``neighbour_radius_m`` of it in the rest pose: the same body part, roughly), or as the whole
body moved (the median motion of the markers tracked frame to frame) when no neighbour is
tracked; so a foot that reappears behind the other leg is looked for where the foot went. Gate: ``gate_m`` + a share
of the marker's own per-frame motion + a growth per frame lost, capped. Unmatched points are
ghosts (counted); unmatched markers are NaN.

Rigid groups. Markers on one bone keep their distances. Where the caller gives such groups
(`rigid_groups_from_joints`), each frame's labels within a group of three or more labelled
markers are permuted to the order whose distances best match the rest pose's
(`repair_rigid_groups`), so a swap inside a foot or the head band, which tracking alone would
carry on for ever, is undone. (Two markers alone cannot be told apart this way.)

Distance bounds. Where the caller gives them (`marker_distance_bounds`: two markers on one
bone are a fixed distance apart, a marker on a bone and one on its child bone within the range
any rotation of the child allows), the labelled markers are checked against them, within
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
marker set's bounds. (Repairing the rigid groups against the shapes seen at the bootstrap,
too, was tried and did not help.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import functools
import itertools

import numpy as np
from scipy.optimize import linear_sum_assignment

from capture.point_distances import squared_distances
from capture.rest_pose_fit import (align_rest_pose, place_rest_markers, rest_pose,
                                    rest_pose_markers)
from solver.conventions import NS_PER_S

__all__ = ["LabellerSettings", "LabelResult", "Labeller", "assign", "rigid_groups_from_joints",
           "repair_rigid_groups", "marker_distance_bounds", "distance_bounds_from_joints",
           "calibrated_bounds", "inconsistent_markers", "assign_consistent"]

_FORBIDDEN = 1e6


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
    it, so ``|r - c|`` to ``r + c``; NaN for every other pair."""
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
    return out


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


@dataclass(frozen=True)
class LabellerSettings:
    """bootstrap_s : seconds from the first frame with points during which the performer
        stands in the rest pose
    bootstrap_gate_m : largest rest-pose marker to point distance accepted at bootstrap
        (the marker set's offsets and the performer's proportions are only approximate)
    min_bootstrap_fraction : the rest-pose fit is accepted when at least this fraction of
        the markers has a point within the gate; until then every marker stays NaN
    heading_steps : headings tried by the first rest-pose fit (evenly over 360 degrees)
    gate_m : base gating distance when tracking
    speed_gate : share of a marker's distance moved in the last frame added to its gate
    lost_gate_growth_m : gate growth per frame a marker has been lost
    max_gate_m : cap of the gate
    neighbour_radius_m : rest-pose distance within which markers predict each other
    pair_tolerance_m : slack of the distance bounds (`inconsistent_markers`), as measured at
        the bootstrap (`calibrated_bounds`)
    consistency_passes : assignments per frame at most, each barring the pairs the last one
        left inconsistent (module docstring)
    """

    bootstrap_s: float = 0.5
    bootstrap_gate_m: float = 0.10
    min_bootstrap_fraction: float = 0.5
    heading_steps: int = 36
    gate_m: float = 0.05
    speed_gate: float = 0.5
    lost_gate_growth_m: float = 0.01
    max_gate_m: float = 0.15
    neighbour_radius_m: float = 0.25
    pair_tolerance_m: float = 0.01
    consistency_passes: int = 2

    def __post_init__(self):
        if not (self.bootstrap_s >= 0 and self.bootstrap_gate_m > 0 and self.gate_m > 0
                and self.speed_gate >= 0 and self.lost_gate_growth_m >= 0
                and self.max_gate_m >= self.gate_m and 0 < self.min_bootstrap_fraction <= 1
                and self.heading_steps >= 1 and self.pair_tolerance_m >= 0
                and self.consistency_passes >= 1):
            raise ValueError(f"inconsistent labeller settings: {self}")


class LabelResult(NamedTuple):
    """positions_world_m : (M, 3), NaN for a marker not found; point_of_marker : (M,) int, the
    row of the points given for each marker, -1 if none; ghosts : points left unlabelled;
    bootstrapping : the frame was labelled from the rest pose; merged : (marker, hidden
    marker) index pairs of the merged blobs whose points were withheld (`capture.merges`)."""

    positions_world_m: np.ndarray
    point_of_marker: np.ndarray
    ghosts: int
    bootstrapping: bool
    merged: tuple[tuple[int, int], ...] = ()


def _nanmedian_axis1(x: np.ndarray) -> np.ndarray:
    """``np.nanmedian(x, axis=1)`` of (K, N, C) with at least one number per (k, c), without
    the masked-array machinery numpy uses for small arrays (a tenth of the time)."""
    ordered = np.sort(x, axis=1)                     # NaN sort last
    count = np.sum(~np.isnan(ordered), axis=1, keepdims=True)
    lo = np.take_along_axis(ordered, (count - 1) // 2, axis=1)
    hi = np.take_along_axis(ordered, count // 2, axis=1)
    return 0.5 * (lo + hi)[:, 0]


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


def _labelled_positions(point_of_marker: np.ndarray, points_world_m: np.ndarray
                        ) -> np.ndarray:
    """(M, 3) the point of each marker (rows of ``points_world_m``), NaN where it has none."""
    positions = np.full((len(point_of_marker), 3), np.nan)
    found = point_of_marker >= 0
    positions[found] = points_world_m[point_of_marker[found]]
    return positions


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
        drop = inconsistent_markers(_labelled_positions(of, points_world_m),
                                    distance_bounds_m, tolerance_m)
        if not drop.any():
            return of
        barred[np.flatnonzero(drop), of[drop]] = True
    of[drop] = -1
    return of


class Labeller:
    """The labelling state of one take (module docstring).

    names : the M marker names, the marker set's order
    rest_world_m : (M, 3) the markers in the skeleton's rest pose (`rest_pose_markers`)
    settings : `LabellerSettings`
    rigid_groups : marker index arrays of markers on one bone (`rigid_groups_from_joints`)
    distance_bounds_m : (M, M, 2) the distances markers keep (`marker_distance_bounds`), or
        None (no check); recalibrated at each bootstrap (`calibrated_bounds`), the active
        ones in `bounds_m`
    Call `predict` for a frame's expected markers (for the correspondence step), then `label`
    with the frame's points; `reset` starts a new take (bootstrap again).
    """

    def __init__(self, names, rest_world_m: np.ndarray,
                 settings: LabellerSettings = LabellerSettings(), rigid_groups=(),
                 distance_bounds_m: np.ndarray | None = None):
        self.names = tuple(names)
        self.settings = settings
        self.rigid_groups = tuple(np.asarray(g, dtype=np.int64) for g in rigid_groups)
        self._set_marker_set(rest_world_m, distance_bounds_m)
        self.reset()

    def _set_marker_set(self, rest_world_m, distance_bounds_m) -> None:
        """Check and keep the rest-pose markers and the marker set's distance bounds, and the
        neighbours the rest pose gives."""
        m = len(self.names)
        rest = np.array(rest_world_m, dtype=float)
        if rest.shape != (m, 3) or not np.all(np.isfinite(rest)):
            raise ValueError(f"rest_world_m must be finite ({m}, 3), got {rest.shape}")
        bounds = None
        if distance_bounds_m is not None:
            bounds = np.array(distance_bounds_m, dtype=float)
            if bounds.shape != (m, m, 2):
                raise ValueError(f"distance_bounds_m must be ({m}, {m}, 2), got {bounds.shape}")
            bounds.setflags(write=False)
        rest.setflags(write=False)
        self.rest_world_m = rest
        self.distance_bounds_m = bounds                    # the marker set's
        d2 = squared_distances(rest, rest)
        self._neighbours = (d2 < self.settings.neighbour_radius_m ** 2) & ~np.eye(m, dtype=bool)

    def use_marker_set(self, rest_world_m: np.ndarray,
                       distance_bounds_m: np.ndarray | None = None) -> None:
        """Label to these rest-pose markers and distance bounds from now on, in the middle of
        a take: the same markers, their offsets measured on the performer
        (`runtime.calibrate_markers`). The rigid groups' shapes and the predictions while
        bootstrapping follow them; a bootstrap already over measures the new bounds on its
        rest-pose frames again (`calibrated_bounds`)."""
        self._set_marker_set(rest_world_m, distance_bounds_m)
        self.bounds_m = self._measured_bounds()

    def reset(self) -> None:
        m = len(self.names)
        self._start_ns: int | None = None       # first frame with points
        self._last_ns: int | None = None
        self._fit: tuple[float, np.ndarray] | None = None
        self._tracking = False
        self._last = np.full((m, 3), np.nan)     # last labelled position per marker
        self._velocity = np.zeros((m, 3))        # m/s, zero unless seen in consecutive frames
        self._lost = np.zeros(m, dtype=np.int64)  # frames since last seen
        self._seen_last = np.zeros(m, dtype=bool)
        self._body = np.zeros(3)                 # cumulative body displacement, metres
        self._body_velocity = np.zeros(3)
        self._body_at_last = np.zeros((m, 3))    # _body when each marker was last seen
        self._others_at_last = np.full((m, m, 3), np.nan)  # [i]: all markers when i was seen
        self._frame_s = None                     # typical frame interval, seconds
        self._own_at: tuple[int, np.ndarray] | None = None  # `_own_prediction`'s last
        self._rest_frames: list[np.ndarray] = []  # labelled markers of the bootstrap frames
        self._rest_observed_m: np.ndarray | None = None    # the same, stacked, once it is over
        self.bounds_m = self.distance_bounds_m    # the active bounds (`calibrated_bounds`)

    @property
    def bootstrapping(self) -> bool:
        return not self._tracking

    @property
    def searching(self) -> bool:
        """The next bootstrap frame fits the rest pose from scratch (every heading of
        `LabellerSettings.heading_steps`), not from the previous frame's fit."""
        return not self._tracking and self._fit is None

    def predict(self, timestamp_ns: int, predicted_world_m: np.ndarray | None = None
                ) -> np.ndarray:
        """Expected markers (M, 3) at ``timestamp_ns`` (NaN where unknown): the fitted rest pose
        while bootstrapping, else the given predictions where finite and the labeller's own
        elsewhere (module docstring)."""
        if not self._tracking:
            if self._fit is None:
                return np.full_like(self.rest_world_m, np.nan)
            return place_rest_markers(self.rest_world_m, *self._fit)
        own = self._own_prediction(int(timestamp_ns))
        if predicted_world_m is None:
            return own
        given = np.asarray(predicted_world_m, dtype=float)
        return np.where(np.isnan(given).any(axis=1, keepdims=True), own, given)

    def _own_prediction(self, stamp: int) -> np.ndarray:
        """The labeller's own expected markers (M, 3) at ``stamp`` (module docstring), read
        only; kept until the next `label` (the correspondence step and the labelling ask for
        the same frame)."""
        if self._own_at is not None and self._own_at[0] == stamp:
            return self._own_at[1]
        dt = (stamp - self._last_ns) / NS_PER_S
        tracked = self._last + self._velocity * dt
        body = self._body + self._body_velocity * dt
        moved = tracked[None] - self._others_at_last                  # (M, M, 3)
        use = self._neighbours & self._seen_last[None] & ~np.isnan(moved[..., 0])
        moved[~use] = np.nan
        has = use.any(axis=1)
        shift = body - self._body_at_last
        if has.any():
            shift[has] = _nanmedian_axis1(moved[has])
        own = np.where(self._seen_last[:, None], tracked, self._last + shift)
        own.setflags(write=False)
        self._own_at = (stamp, own)
        return own

    def gates(self) -> np.ndarray:
        """(M,) gating distances of the next frame, metres."""
        s = self.settings
        if not self._tracking:
            return np.full(len(self.names), s.bootstrap_gate_m)
        step = np.linalg.norm(self._velocity, axis=1) * (self._frame_s or 0.0)
        return np.minimum(s.gate_m + s.speed_gate * step + s.lost_gate_growth_m * self._lost,
                          s.max_gate_m)

    def label(self, points_world_m: np.ndarray, timestamp_ns: int,
              predicted_world_m: np.ndarray | None = None, merges=None) -> LabelResult:
        """Label one frame's points (P, 3) at ``timestamp_ns`` (non-decreasing over calls);
        ``predicted_world_m`` (M, 3) as in `predict`. ``merges(point_of_marker)``: the
        (marker, hidden marker) pairs of merged blobs among a tracking frame's labels
        (`capture.merges.merged_pairs`, which knows the images), whose markers are left
        unlabelled: a merged blob's point lies between two markers and is neither's. Returns
        `LabelResult`."""
        points = np.asarray(points_world_m, dtype=float).reshape(-1, 3)
        points = points[~np.isnan(points).any(axis=1)]
        stamp = int(timestamp_ns)
        merged = ()
        if self._start_ns is None and len(points):
            self._start_ns = stamp
        if (not self._tracking and self._start_ns is not None and self._fit is not None
                and stamp - self._start_ns >= self.settings.bootstrap_s * NS_PER_S):
            self._tracking = True
            self._calibrate()
        if self._tracking:
            expected = self.predict(stamp)
            if predicted_world_m is not None:       # the solver's, or else the labeller's
                expected = np.stack([np.asarray(predicted_world_m, dtype=float), expected])
            of = self._track(expected, points)
            if merges is not None:
                merged = tuple(merges(of))
                of[[a for a, _ in merged]] = -1
        else:
            of = self._bootstrap(points)
        positions = _labelled_positions(of, points)
        found = of >= 0
        if not self._tracking and found.any():
            self._rest_frames.append(positions)
        self._update(positions, found, stamp)
        ghosts = len(points) - int(found.sum())
        return LabelResult(positions, of, ghosts, not self._tracking, merged)

    def _calibrate(self) -> None:
        """At the end of the bootstrap: the distance bounds measured on its frames."""
        if self._rest_frames:
            self._rest_observed_m = np.stack(self._rest_frames)
        self._rest_frames = []
        self.bounds_m = self._measured_bounds()

    def _measured_bounds(self) -> np.ndarray | None:
        """The marker set's distance bounds measured on the bootstrap's frames once it is over
        (`calibrated_bounds`), else as they are."""
        if self._rest_observed_m is None or self.distance_bounds_m is None:
            return self.distance_bounds_m
        return calibrated_bounds(self.distance_bounds_m, self.rest_world_m,
                                 self._rest_observed_m)

    def _track(self, expected: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Labels (M,) of a tracking frame (`assign_consistent`)."""
        s = self.settings
        return assign_consistent(expected, points, self.gates(), self.rest_world_m,
                                 self.rigid_groups, self.bounds_m,
                                 s.pair_tolerance_m, s.consistency_passes)

    def _bootstrap(self, points: np.ndarray) -> np.ndarray:
        s = self.settings
        of = np.full(len(self.names), -1, dtype=np.int64)
        if len(points) < 3:
            return of
        heading, translation, _ = align_rest_pose(self.rest_world_m, points, s.bootstrap_gate_m,
                                                  self._fit, s.heading_steps)
        expected = place_rest_markers(self.rest_world_m, heading, translation)
        of = assign(expected, points, np.full(len(self.names), s.bootstrap_gate_m))
        if np.mean(of >= 0) < s.min_bootstrap_fraction:
            self._fit = None                     # not the rest pose (yet): try afresh
            return np.full(len(self.names), -1, dtype=np.int64)
        self._fit = (heading, translation)
        return of

    def _update(self, positions: np.ndarray, found: np.ndarray, stamp: int) -> None:
        if self._last_ns is not None and stamp > self._last_ns:
            dt = (stamp - self._last_ns) / NS_PER_S
            self._frame_s = dt if self._frame_s is None else min(self._frame_s, dt)
            both = found & self._seen_last
            if both.any():
                step = np.median(positions[both] - self._last[both], axis=0)
                self._body_velocity = step / dt
                self._body = self._body + step
            # zero for a marker found again: its displacement over the gap as its velocity was
            # measured worse (BENCHMARKS.md, issue 19: a wrong point found again then throws
            # the next prediction off)
            velocity = np.zeros_like(self._velocity)
            velocity[both] = (positions[both] - self._last[both]) / dt
            self._velocity = velocity
        if not self._tracking and self._fit is not None:
            # Markers not seen in this rest-pose frame are where the rest pose puts them.
            self._last[~found] = place_rest_markers(self.rest_world_m, *self._fit)[~found]
            self._body_at_last[~found] = self._body
        self._last[found] = positions[found]
        self._body_at_last[found] = self._body
        self._others_at_last[found] = self._last * np.where(found, 1.0, np.nan)[:, None]
        self._lost = np.where(found, 0, self._lost + 1)
        self._seen_last = found.copy()
        self._last_ns = stamp
        self._own_at = None
