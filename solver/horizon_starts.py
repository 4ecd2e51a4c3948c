"""Where the receding horizon starts: a take's first frame solved from several starts, and a
limb solved afresh when its marker stays far off; a part of `solver.horizon.RecedingHorizon`
(`StartSearch`).
"""

from __future__ import annotations

import numpy as np

from solver.constraints import ConstraintSet, PointPosition
from solver.horizon_equations import INITIAL_DAMPING
from solver.marker_noise import inlier_probability, isotropic, marker_log_likelihood
from solver.objective import FRAME_HEADING, FRAME_POS
from solver.pose import NUM_TILT
from solver.synthesis import heading_from_points

#: Gauss-Newton iterations for a take's first frame, from the best of its starts (and 8,
#: `solver.horizon.START_ITERATIONS`, for the frames after it while the history is still
#: the padding before it): the body is still being found
#: (`test_a_swapped_pair_on_the_first_frame_is_outgrown_within_a_second` is met from 8 on,
#: not at 4; each costs about a frame's time at 30 fps).
FIRST_FRAME_ITERATIONS = 15
#: A take's first frame is solved from several starts (`RecedingHorizon._best_start`): the
#: state density's mean pose and each of its components' means, at the heading the markers
#: suggest; each start gets this many iterations, and the one of least objective goes on to
#: `FIRST_FRAME_ITERATIONS`. Measured (`bench.live.bench_live_start`, 109 starts mid-motion on
#: held-out performers): wrong starts 9.2 -> 7.3 % with six markers, 1.8 -> 0.9 % dense;
#: adding the heading turned by 90, 180 and 270 degrees found no more and cost 4x the time,
#: and the turns alone made six markers worse (11.9 %).
START_CANDIDATE_ITERATIONS = 4
#: A marker the body's prediction has not taken in (`RecedingHorizon._inlier_probabilities`)
#: in this many frames in a row that it was seen in is far off its body point for longer than
#: a swap or a ghost lasts: the limb it is on may have settled wrong (a flipped arm, an arm
#: that moved faster than predicted), and the limb is solved afresh
#: (`RecedingHorizon._reinitialise`). Measured (BENCHMARKS.md, issue 18, session 12): at 10,
#: wrong mid-motion starts 7.3 -> 3.7 % (six markers) and 0.9 -> 0 % (dense), the live
#: walks' errors lower or equal, six clean markers' jitter 1.13 -> 1.20; at 5, the starts
#: gain about as much but that jitter rises to 1.32.
REINIT_FRAMES = 10


class StartSearch:
    """`RecedingHorizon`'s starts and re-initialisations (module docstring); the state they
    read is `RecedingHorizon`'s."""

    def _reinitialise(self, markers_world_m: np.ndarray, far: np.ndarray) -> None:
        """Markers ``far`` have been far off their body points for `REINIT_FRAMES` frames:
        the limbs they are on may have settled in the wrong basin.

        The newest frame is solved as a take's first (markers only, no history, every marker
        taken in) from the pose it has now, and from that pose with each far marker's limb
        (`_limb_joints`) put in each start pose of `_start_candidates`. Each is scored by the
        frame's posterior under the markers' outlier mixture (`_mixture_objective`), among
        those that explain the far markers: a marker no pose reaches (a ghost) costs every
        pose the same. If a limb's start scores best, the newest frame moves to its basin,
        the far markers are taken in (and for `REINIT_FRAMES` more frames without being
        judged: the dynamics still carry the old basin into the predictions), and the window
        is solved again with its history (no reset). Otherwise nothing changes, and the
        markers are taken in again after ``noise_s`` as before.
        """
        # The candidates are solved in a take's first-frame state (`reset`, `_only_frame`);
        # the horizon's own state is put back afterwards, whichever wins.
        kept = {k: (v.copy() if hasattr(v, "copy") else v) for k, v in vars(self).items()}
        current = self._known()[-1].copy()
        self.reset()
        self._only_frame(markers_world_m)
        fresh = self._start_candidates(markers_world_m)
        chains: dict[int, list[int]] = {}       # per limb (its top joint), its longest chain
        for m in far:
            chain = self._limb_joints(self.marker_joints[m])
            if chain and len(chain) > len(chains.get(chain[-1], ())):
                chains[chain[-1]] = chain
        limbs = [self._with_limb(current, chain, start) for chain in chains.values()
                 for start in fresh]
        which, best, cost = self._best_start(
            [current] + limbs, lambda v: self._mixture_objective(v, markers_world_m, far))
        vars(self).update(kept)
        if which <= 0 or not np.isfinite(cost):
            return
        # The newest frame moves to the limb's better basin, the far markers are taken in,
        # and the window is solved again with the history: the frames before follow through
        # the dynamics, with no restart.
        self.variables = self.variables.copy()
        self.variables[-1] = best
        self.inlier_probability = self.inlier_probability.copy()
        self.inlier_probability[-1, far] = 1.0
        self._rejected_run[far] = 0
        self._trusted[far] = REINIT_FRAMES
        lin = self._linearise(self._known(), eliminate_at=INITIAL_DAMPING)
        solved = self._solve(lin, FIRST_FRAME_ITERATIONS)
        self.history, self.variables = solved[:len(self.history)], solved[len(self.history):]
        self.reinitialised += 1

    def _mixture_objective(self, v: np.ndarray, markers_world_m: np.ndarray,
                           explained: np.ndarray | None = None) -> float:
        """-2 log posterior (up to a constant) of a frame v (n,) seen alone: its markers
        (M, 3) under the measurement-or-outlier mixture at their noise scales
        (`solver.marker_noise.marker_log_likelihood`) and the state density; infinite
        unless the markers ``explained`` (indices) are then more likely measurements than
        outliers (a limb that does not reach the far markers is no reason to move it)."""
        error = self._marker_points(v[None], keep=False)[0] - markers_world_m
        seen = ~np.any(np.isnan(error), axis=1)
        if explained is not None:
            sigma = self.marker_sigma_m[explained]
            if not np.all(inlier_probability(error[explained], isotropic(sigma)) > 0.5):
                return np.inf
        log_markers = marker_log_likelihood(error[seen], self.marker_sigma_m[seen]).sum()
        return float(-2.0 * log_markers
                     - 2.0 * self.model.calibration.state_prior.log_density(v[self._states]))

    def _limb_joints(self, joint: int) -> list[int]:
        """The joint and its ancestors up to (not including) the first that branches, the
        root never: the limb a marker on ``joint`` is on (a hand's arm up to the shoulder)."""
        skeleton, out = self.layout.skeleton, []
        while joint > 0:
            out.append(joint)
            joint = int(skeleton.parents[joint])
            if len(skeleton.children(joint)) > 1:
                break
        return out

    def _with_limb(self, v: np.ndarray, joints, start: np.ndarray) -> np.ndarray:
        """The frame ``v`` (n,) with the rotations of ``joints`` those of frame ``start``, in
        the model's space (the features' projection onto the PCA)."""
        pca = self.model.pca
        y, y_start = pca.features_from_states(np.stack([v[self._states], start[self._states]]))
        dims = self._feature_dims(joints)
        y[dims] = y_start[dims]
        out = v.copy()
        out[self._states] = pca.states_from_features(y)
        return out

    def _feature_dims(self, joints) -> np.ndarray:
        """The feature vector's entries for the modelled ones of ``joints``."""
        modelled = list(self.layout.modelled_joints)
        return np.array([NUM_TILT + 3 * modelled.index(j) + a for j in joints if j in modelled
                         for a in range(3)], dtype=np.int64)

    def _best_start(self, starts: list[np.ndarray], objective=None
                    ) -> tuple[int, np.ndarray, float]:
        """A take's first frame (or the first after the body was lost), globally: every one
        of ``starts`` (`_start_candidates`) gets `START_CANDIDATE_ITERATIONS` of the first
        frame's solve, and the one of least ``objective`` (a function of the frame;
        `_first_frame_objective` by default) is kept (the first of equals). Returns its
        index, the frame it ended at and its objective."""
        objective = self._first_frame_objective if objective is None else objective
        best, best_cost, which = None, np.inf, -1
        for i, start in enumerate(starts):
            self.variables = start[None]
            lin = self._linearise(self.variables, eliminate_at=INITIAL_DAMPING)
            v = self._solve(lin, START_CANDIDATE_ITERATIONS)[0]
            cost = objective(v)
            if cost < best_cost:
                best, best_cost, which = v, cost, i
        return which, best, best_cost

    def _start_candidates(self, markers_world_m: np.ndarray) -> list[np.ndarray]:
        """The first frame's starts: `_first_frame` (the mean pose), and the same in each
        state density component's mean pose."""
        first = self._first_frame(markers_world_m)
        prior = self.model.calibration.state_prior
        out = [first]
        for pose in (prior.means if prior.num_components > 1 else ()):
            v = first.copy()
            v[self._states] = pose
            out.append(v)
        return out

    def _first_frame_objective(self, v: np.ndarray) -> float:
        """-2 log posterior (up to a constant) of a first frame v (n,): its markers at their
        current weights and the state density, exactly (not majorised)."""
        terms = self._marker_weights()
        r = self._marker_residuals(self._marker_points(v[None], keep=False), terms)
        return float(r.ravel() @ r.ravel()
                     - 2.0 * self.model.calibration.state_prior.log_density(v[self._states]))

    def _first_frame(self, markers_world_m: np.ndarray) -> np.ndarray:
        """The mean pose, at the markers' centre (or the body root's marker), facing them."""
        v = np.zeros(self.frame_size)
        seen = ~np.any(np.isnan(markers_world_m), axis=1)
        root = self.layout.body_root
        on_root = seen & (self.marker_joints == root) & ~np.any(self.marker_offsets_m, axis=1)
        if on_root.any():
            v[FRAME_POS] = markers_world_m[on_root][0]
        elif seen.any():
            v[FRAME_POS] = markers_world_m[seen].mean(axis=0)
        frames = np.zeros(1, dtype=np.int64)
        positions = tuple(PointPosition(int(j), off, frames, markers_world_m[None, i])
                          for i, (j, off) in enumerate(zip(self.marker_joints,
                                                           self.marker_offsets_m)))
        cs = ConstraintSet(1, self.fps, positions=positions)
        v[FRAME_HEADING] = heading_from_points(self.layout, self.model, cs,
                                               v[None, FRAME_POS])[0]
        return v
