"""Labelling unlabelled 3D points to the marker set, frame after frame.

Bootstrap. For the first `LabellerSettings.bootstrap_s` of a take the performer stands in the
skeleton's rest pose (T-pose). The rest pose's markers
(`capture.rest_pose_fit.rest_pose_markers`) are placed on the observed cloud by a rigid fit
with a rotation about the world's up axis only (the performer stands upright;
`align_rest_pose`: a search over headings, each refined by a few trimmed ICP steps), and the
markers are assigned to the points by optimal assignment with a gating distance. The
bootstrap's frames are one pose seen again and again, so the fit taken is the one that fits
all of them best: every frame searches afresh, the fits so far are moved on to the new frame
(the performer may sway) and add its score (`rest_pose_scores`) to theirs, and a new frame's
fits are scored on every frame so far. So one frame whose points fit the pose turned half
round (side-on, a body's two sides differ mostly in depth) does not set it for the take. At
the bootstrap's end every one of its frames is labelled by that fit.

Tracking. Afterwards each marker is predicted at the new frame's time. Predictions come from the
caller (the live solver's predicted markers) and from the labeller itself; the labeller's own:
constant velocity for a marker seen in the last frame; for a marker lost for a while, its last
position moved as its neighbours moved since (the median displacement of the tracked markers
within ``neighbour_radius_m`` of it in the rest pose: the same body part, roughly), or as the
whole body moved (the median motion of the markers tracked frame to frame) when no neighbour is
tracked. The markers seen in the last frame are assigned first (`assign`: Hungarian on squared
distances, pairs beyond a marker's gate refused), a point's distance to a marker being the
smaller over the two predictions (a solver that lags a fast limb must not lose its markers).
With the body's predictions, the lost markers then take the points left by
`capture.reacquisition.reacquire`, on the body's prediction alone: a lost limb's markers are
matched as a group by their shape, and a point two lost markers could both take is neither's
unless one is much the nearer (the labeller's own prediction of a lost marker follows
whatever point it was last given, so it carries a wrong label on); then, with distance
bounds, by elimination (`capture.reacquisition.eliminated_points`): a free point only one
unlabelled marker can be, by its distances to the labelled ones, is that marker's. Without
them, every marker is assigned at once as the tracked ones are. Gate: ``gate_m`` + a share of the
marker's own per-frame motion + a growth per frame lost, capped; then widened for the points'
own noise, measured on the bootstrap's rest pose, up to half the distance to the marker's
nearest neighbour (`capture.gating`). Unmatched points are ghosts (counted); unmatched
markers are NaN.

One frame's assignment, the rigid groups and the distance checks are `capture.assignment`'s
(`assign_consistent`); the distances markers keep, and how they are measured at the bootstrap,
are `capture.distance_bounds`'s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from capture.assignment import assign, assign_consistent, labelled_positions
from capture.distance_bounds import calibrated_bounds
from capture.gating import distance_tolerance_m, noise_gates_m, rest_noise_covariance
from capture.reacquisition import eliminated_points, reacquire
from capture.point_distances import squared_distances
from capture.rest_pose_fit import (place_rest_markers, refined_rest_poses, rest_pose_candidates,
                                   rest_pose_scores)
from solver.conventions import NS_PER_S

__all__ = ["LabellerSettings", "LabelResult", "Labeller"]

#: The bootstrap's fits kept to be scored on the frames to come, the best so far: a bound on
#: the work, not a setting (every frame adds its own search's fits again).
_BOOTSTRAP_CANDIDATES = 8


@dataclass(frozen=True)
class LabellerSettings:
    """bootstrap_s : seconds from the first frame with points during which the performer
        stands in the rest pose
    bootstrap_gate_m : largest rest-pose marker to point distance accepted at bootstrap
        (the marker set's offsets and the performer's proportions are only approximate)
    min_bootstrap_fraction : the rest-pose fit is accepted when at least this fraction of
        the markers there could be (the fewer of the markers and the points; a side view
        sees half the markers) has a point within the gate, and three at least; until then
        every marker stays NaN
    heading_steps : headings tried by the first rest-pose fit (evenly over 360 degrees)
    gate_m : base gating distance when tracking
    speed_gate : share of a marker's distance moved in the last frame added to its gate
    lost_gate_growth_m : gate growth per frame a marker has been lost
    max_gate_m : cap of the motion's gate (the noise's widening, `capture.gating`, comes on top)
    neighbour_radius_m : rest-pose distance within which markers predict each other
    pair_tolerance_m : slack of the distance bounds (`inconsistent_markers`), as measured at
        the bootstrap (`calibrated_bounds`); the points' noise is added to it
        (`Labeller.pair_tolerance_m`)
    consistency_passes : assignments per frame at most, each barring the pairs the last one
        left inconsistent (module docstring)
    shape_fit_m : how near the shifted prediction of a group of lost markers their points
        must lie (`capture.reacquisition`, where the sweep that chose it is)
    contest_ratio : a point two lost markers could take goes to one this many times nearer
        than every other, else to none (`capture.reacquisition`, the sweep that chose it)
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
    shape_fit_m: float = 0.03
    contest_ratio: float = 0.25

    def __post_init__(self):
        if not (self.bootstrap_s >= 0 and self.bootstrap_gate_m > 0 and self.gate_m > 0
                and self.speed_gate >= 0 and self.lost_gate_growth_m >= 0
                and self.max_gate_m >= self.gate_m and 0 < self.min_bootstrap_fraction <= 1
                and self.heading_steps >= 1 and self.pair_tolerance_m >= 0
                and self.consistency_passes >= 1 and self.shape_fit_m > 0
                and 0 <= self.contest_ratio <= 1):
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
        np.fill_diagonal(d2, np.inf)
        self._nearest_m = np.sqrt(d2.min(axis=1))           # to the nearest other marker

    def use_marker_set(self, rest_world_m: np.ndarray,
                       distance_bounds_m: np.ndarray | None = None) -> None:
        """Label to these rest-pose markers and distance bounds from now on, in the middle of
        a take: the same markers, their offsets measured on the performer
        (`runtime.cameras.calibrate_markers`). The rigid groups' shapes and the predictions while
        bootstrapping follow them; a bootstrap already over measures the new bounds on its
        rest-pose frames again (`calibrated_bounds`)."""
        self._set_marker_set(rest_world_m, distance_bounds_m)
        self.bounds_m = self._measured_bounds()

    def reset(self) -> None:
        m = len(self.names)
        self._start_ns: int | None = None       # first frame with points
        self._last_ns: int | None = None
        self._start_bootstrap()
        #: counts the times the bootstrap's fit turned from the one whose labels were given
        #: out: a solver following the labels starts afresh when it changes (the labels
        #: before were of a body turned or moved, `runtime.live.body_following`)
        self.label_epoch = 0
        self._given_fit: tuple[float, np.ndarray] | None = None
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
        self._rest_observed_m: np.ndarray | None = None  # the bootstrap's markers (F, M, 3)
        self.bounds_m = self.distance_bounds_m    # the active bounds (`calibrated_bounds`)
        self.noise_covariance_m2 = None           # the points' noise, at the bootstrap's end

    @property
    def bootstrapping(self) -> bool:
        return not self._tracking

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

    def pair_tolerance_m(self) -> float:
        """The distance bounds' slack, metres: the settings', widened for the points' noise
        once the bootstrap has measured it (`capture.gating.distance_tolerance_m`)."""
        return distance_tolerance_m(self.settings.pair_tolerance_m, self.noise_covariance_m2)

    def gates(self) -> np.ndarray:
        """(M,) gating distances of the next frame, metres: the motion's, widened for the
        points' noise (`capture.gating.noise_gates_m`) once the bootstrap has measured it."""
        s = self.settings
        if not self._tracking:
            return np.full(len(self.names), s.bootstrap_gate_m)
        step = np.linalg.norm(self._velocity, axis=1) * (self._frame_s or 0.0)
        gates = np.minimum(s.gate_m + s.speed_gate * step + s.lost_gate_growth_m * self._lost,
                           s.max_gate_m)
        return noise_gates_m(gates, self.noise_covariance_m2, self._nearest_m)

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
        positions = labelled_positions(of, points)
        found = of >= 0
        self._update(positions, found, stamp)
        ghosts = len(points) - int(found.sum())
        return LabelResult(positions, of, ghosts, not self._tracking, merged)

    def _calibrate(self) -> None:
        """At the end of the bootstrap: its frames labelled by the rest pose's final fit (moved
        on to each, as the performer may sway), and the distance bounds and the points' noise
        measured on them."""
        frames = []
        for points in self._boot_points:
            fit = refined_rest_poses(self.rest_world_m, points, self.settings.bootstrap_gate_m,
                                     np.array([self._fit[0]]), self._fit[1][None])
            frames.append(labelled_positions(self._rest_labels((fit[1][0], fit[2][0]), points),
                                             points))
        self._boot_points = []
        self._rest_observed_m = np.stack(frames)
        self.bounds_m = self._measured_bounds()
        self.noise_covariance_m2 = rest_noise_covariance(self._rest_observed_m)

    def _measured_bounds(self) -> np.ndarray | None:
        """The marker set's distance bounds measured on the bootstrap's frames once it is over
        (`calibrated_bounds`), else as they are."""
        if self._rest_observed_m is None or self.distance_bounds_m is None:
            return self.distance_bounds_m
        return calibrated_bounds(self.distance_bounds_m, self.rest_world_m,
                                 self._rest_observed_m)

    def _track(self, expected: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Labels (M,) of a tracking frame: the markers seen in the last frame by
        `assign_consistent` on both predictions, the lost ones by `reacquire` on the body's
        alone (the labeller's own where the body has none), then the rigid groups and the
        distance bounds over all of them again (module docstring)."""
        s = self.settings
        gates, tolerance = self.gates(), self.pair_tolerance_m()
        if expected.ndim == 2:                   # no body: every marker by its own prediction
            return assign_consistent(expected, points, gates, self.rest_world_m,
                                     self.rigid_groups, self.bounds_m, tolerance,
                                     s.consistency_passes)
        lost = self._lost > 0
        of = assign_consistent(np.where(lost[None, :, None], np.nan, expected), points, gates,
                               self.rest_world_m, self.rigid_groups, self.bounds_m,
                               tolerance, s.consistency_passes)
        body = np.where(np.isnan(expected[0]).any(axis=1, keepdims=True), expected[1],
                        expected[0])
        of = reacquire(body, points, of, lost, self._neighbours, gates, s.shape_fit_m,
                       s.contest_ratio)
        if self.bounds_m is not None:
            of = eliminated_points(points, of, lost, self.bounds_m, tolerance)
        return assign_consistent(labelled_positions(of, points), points, gates,
                                 self.rest_world_m, self.rigid_groups, self.bounds_m,
                                 tolerance, s.consistency_passes)

    def _bootstrap(self, points: np.ndarray) -> np.ndarray:
        """Labels (M,) of a bootstrap frame: the rest pose placed as fits all of the bootstrap's
        frames best (module docstring), or none while it fits too few markers."""
        s = self.settings
        none = np.full(len(self.names), -1, dtype=np.int64)
        if len(points) < 3:
            return none
        rest, gate = self.rest_world_m, s.bootstrap_gate_m
        self._boot_points.append(points)
        # The fits so far follow the performer on to this frame and add its score to theirs;
        # this frame's own search's fits are scored on every frame so far, where they stand.
        headings, translations, totals = self._candidates
        if len(totals):
            kept, headings, translations = refined_rest_poses(rest, points, gate, headings,
                                                              translations)
            totals = totals[kept] + rest_pose_scores(rest, points, headings, translations,
                                                     gate)
        new = rest_pose_candidates(rest, points, gate, None, s.heading_steps)
        fresh = ~np.any(self._same_fits(*new, headings, translations), axis=1)
        new = (new[0][fresh], new[1][fresh])
        new_totals = sum(rest_pose_scores(rest, frame, *new, gate)
                         for frame in self._boot_points)
        headings = np.concatenate([headings, new[0]])
        translations = np.concatenate([translations, new[1]])
        totals = np.concatenate([totals, new_totals])
        keep = np.argsort(totals, kind="stable")[:_BOOTSTRAP_CANDIDATES]
        self._candidates = (headings[keep], translations[keep], totals[keep])
        fit = (float(headings[keep[0]]), translations[keep[0]])
        of = self._rest_labels(fit, points)
        if np.sum(of >= 0) < max(3.0, s.min_bootstrap_fraction * min(len(of), len(points))):
            self._start_bootstrap()              # not the rest pose (yet): try afresh
            return none
        given = self._given_fit
        if given is not None and not self._same_fits(
                np.array([fit[0]]), fit[1][None], np.array([given[0]]), given[1][None])[0, 0]:
            self.label_epoch += 1                # the labels given so far were another fit's
        self._fit = self._given_fit = fit
        return of

    def _same_fits(self, headings_a: np.ndarray, translations_a: np.ndarray,
                   headings_b: np.ndarray, translations_b: np.ndarray) -> np.ndarray:
        """(A, B) bool: rest-pose placements that are one, within the heading search's
        resolution and the bootstrap's gate."""
        s = self.settings
        turn = np.abs(np.angle(np.exp(1j * (headings_a[:, None] - headings_b[None]))))
        shift = np.linalg.norm(translations_a[:, None] - translations_b[None], axis=2)
        return (turn <= np.pi / s.heading_steps) & (shift <= s.bootstrap_gate_m)

    def _rest_labels(self, fit: tuple[float, np.ndarray], points: np.ndarray) -> np.ndarray:
        """Labels (M,) of a frame's points by the rest pose placed at ``fit``."""
        expected = place_rest_markers(self.rest_world_m, *fit)
        return assign(expected, points, np.full(len(self.names), self.settings.bootstrap_gate_m))

    def _start_bootstrap(self) -> None:
        """Forget the rest pose's fit and the frames it was chosen on."""
        self._fit: tuple[float, np.ndarray] | None = None
        self._boot_points: list[np.ndarray] = []    # the points of the bootstrap's frames
        #: the fits scored on them: headings, translations and the sums of their scores
        self._candidates = (np.zeros(0), np.zeros((0, 3)), np.zeros(0))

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
