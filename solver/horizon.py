"""The receding horizon: the MAP objective over a short sliding window, per frame.

Each new marker frame joins a window of at most ``window`` frames. The frame that falls out of
the window is committed to the history: the m frames the window's dynamics reach back to.
The history is not taken as exact. It is solved with the window, under a Gaussian prior that
holds what the terms of every earlier frame said about it: when a frame leaves the window, its
terms (markers, pose prior, dynamics, root) and the old prior are marginalised onto the new
history (`solver.marginal`; a sliding-window filter, the arrival cost of moving-horizon
estimation). So a short window forgets nothing, the posterior's uncertainty carries the
history's (a hand unseen for a second is uncertain by as much as it could have moved), and a
marker back after a gap is judged against that. The new frame is warm-started by
extrapolating the learned dynamics (states) and constant velocity (root position and
heading); then at most ``iterations`` damped Gauss-Newton (Levenberg-Marquardt) steps run on
history and window, and a pose is emitted: the newest frame (``lag = 0``) or frame
``t - lag``, optionally extrapolated ``predict`` frames ahead. All of this up to the markers
is known before the frame arrives: `RecedingHorizon.prepare` shifts the window (the
marginalisation), warm-starts and linearises there (markers' Jacobian, priors' majorisers and
normal equations), and `step` adds the markers' part, so a caller with idle time between
frames (the live loop) takes it off the frame's latency; `step` prepares itself otherwise.

The terms are negative log-densities of the model's calibrated densities
(`solver.calibration`) and of the markers, per window frame t:

markers
    every observed marker's likelihood in metres (`solver.marker_noise`): a Gaussian
    measurement of the marker's own noise scale sigma_i (estimated from the fourth differences
    of its track over the last ``noise_s`` seconds, so clean markers are fitted and noisy
    ones filtered), or an outlier; each marker's probability of being a measurement is taken
    as its frame arrives, from its prediction error under the predictive covariance
    (`_inlier_probabilities`), and weights its residual for as long as the frame is in the
    window. A swapped or ghost marker far outside what the body could do loses its pull; a
    body that is off as a whole does not. NaN markers drop out. Jacobians from
    `solver.pose.pose_point_jacobian`, the same code as the offline solver's.
dynamics
    the calibrated innovation mixture over the whole ``z_t = x_t - mu - sum_i A_i (x_{t-i} -
    mu)`` (majorised: responsibilities fixed for the frame), the past frames from the window
    or the history. The horizon runs open-ended, so it uses the transition
    scaled to a spectral radius of at most 1 (`stabilised_transition`): a learned mode that
    grows would otherwise carry the joints the markers do not pin off without bound
    (BENCHMARKS.md). The anchor ``mu`` is the mean state of the committed frames over the last
    ``anchor_s`` seconds (the motion's own recent mean, as the offline solver anchors on its
    keys' mean).
pose prior
    the calibrated state mixture p(x) (majorised) at every window frame, raised to the power
    ``pose_prior`` (1 by default): what holds the joints the markers cannot see near the
    poses a held-out performer takes.
root
    a Gaussian on the root's per-frame acceleration, position and heading, with the scales
    learned from the training clips (`Calibration.root_acceleration_sigma`).
history prior
    the Gaussian over the m history frames from the marginalisation above. The frames before
    a take's first are unknown: draws from the calibrated state density, with vague roots
    (`_padding_prior`); the markers of the first frames, which arrive before anything predicts
    them and so are never judged, do not join the history (a wrong first fit is forgotten).

The window is `DEFAULT_WINDOW` frames (``lag + 1`` at least); a wider one relinearises the
markers of more of the recent past. The normal equations over the m history and F window
frames are a dense ((m + F) n x (m + F) n) system, n = 4 + dx. `prepare` eliminates the history
frames from it (their Schur complement, `solver.marginal.eliminated`), so a frame's step
factorises only the window's F n x F n system and recovers the history's step by one
triangular solve.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.linalg.lapack import dpotrf, dpotrs

from solver.constraints import ConstraintSet, PointPosition
from solver.kernels import warm_up
from solver.kinematics import forward_kinematics, points_world
from solver.marginal import Elimination, GaussianPrior, eliminated, marginalised
from solver.marker_noise import (DEFAULT_SIGMA_M, inlier_probability, isotropic,
                                 marker_log_likelihood, robust_sigma_m)
from solver.model import StatisticalModel, stabilised_transition
from solver.objective import (FRAME_HEADING, FRAME_POS, PriorWeights, frame_states,
                              mixture_whitening, root_acceleration_sqrt_precision)
from solver.pose import (NUM_GLOBAL, NUM_TILT, PoseFeatures, local_rotations, local_translations,
                         pose_point_jacobian)
from solver.posterior import (dense_frame_covariance, joint_position_sigma_m, state_offset_map,
                              style_bias, with_style)
from solver.skeleton import Skeleton
from solver.synthesis import heading_from_points, output_layout

#: When the observed markers lie this far (median, metres) from the warm start, the body is
#: lost (a performer re-entering, a recording looping back): the horizon starts afresh.
RESET_DISTANCE_M = 0.5
#: Frames whose markers are relinearised per new frame by default. The history prior keeps
#: what every older frame said, so a wider window changes little (BENCHMARKS.md, issue 17:
#: on the held-out walks windows 1 and 2 are within 0.05 cm of each other, six markers clean
#: and damaged, dense clean and damaged), and window 1 is the cheapest: `pantomap live --pace
#: realtime` solved all 150 frames of the bundled take at a solve p50 of 4.7 ms (window 2:
#: 140 at 6.0 ms, with 15 start iterations), on this project's machine.
DEFAULT_WINDOW = 1
#: The scale (m, rad) of what is known of a root no term reaches (the frames before a take's
#: first, `RecedingHorizon._padding_prior`): vague, and immaterial while nothing else touches it.
VAGUE_ROOT_SIGMA = 1.0
#: Fewest frames the markers' scales are estimated over.
MIN_NOISE_FRAMES = 10
#: Gauss-Newton iterations for a take's first frame, from the best of its starts, and for
#: the frames after it while the history is still the padding before it: the body is still
#: being found (`test_a_swapped_pair_on_the_first_frame_is_outgrown_within_a_second` is met
#: from 8 on, not at 4; each costs about a frame's time at 30 fps).
FIRST_FRAME_ITERATIONS = 15
START_ITERATIONS = 8
#: A take's first frame is solved from several starts (`RecedingHorizon._best_start`): the
#: state density's mean pose and each of its components' means, at the heading the markers
#: suggest; each start gets this many iterations, and the one of least objective goes on to
#: `FIRST_FRAME_ITERATIONS`. Measured (`bench.bench_live_start`, 109 starts mid-motion on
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
#: An iteration that lowers the objective (-2 log posterior, so a chi-square) by less than
#: this ends the solve: a posterior density ratio of exp(5e-4), far below what any data or
#: test could tell apart. Start frames converge in 3-5 iterations by it, not their 8 or 15.
CONVERGED_DECREASE = 1e-3
#: Levenberg-Marquardt damping: initial value (relative to the normal matrix's diagonal), and
#: the factor it grows by when a step does not lower the objective.
INITIAL_DAMPING = 1e-4
DAMPING_GROWTH = 10.0
MAX_DAMPING_TRIALS = 4


#: The most frames a window, lag or prediction may span: 10 s at 30 fps (the window is
#: re-solved every frame, so its cost grows with it; the default is a few frames).
MAX_WINDOW = 300


@dataclass(frozen=True)
class HorizonSettings:
    """window : frames whose markers are relinearised at each new frame (>= lag + 1)
    iterations : Gauss-Newton iterations per new frame
    lag : emit frame t - lag (0: the newest)
    predict : extrapolate the emitted pose this many frames ahead with the dynamics
    pose_prior : the calibrated state density at every frame is raised to this power (1: the
        density; 0: none)
    anchor_s : the dynamics move about the mean state of the last anchor_s seconds
    noise_s : each marker's noise scale is estimated over its last noise_s seconds
        (`solver.marker_noise`); a marker rejected as an outlier for that long is taken in
        again
    prior : dynamics and root weights (`PriorWeights`; root_velocity is not used live)
    uncertainty : track, frame by frame, the bias a take's style leaves in the history
        (`RecedingHorizon._style_bias`, about 1 ms a frame in `prepare`), so that
        `RecedingHorizon.joint_sigma_m` includes it; without it, the scales are the
        posterior's of the objective alone (over-confident where only the prior sees the
        pose). `pantomap live --uncertainty` sets it.
    """

    window: int = DEFAULT_WINDOW
    iterations: int = 1
    lag: int = 0
    predict: int = 0
    pose_prior: float = 1.0
    anchor_s: float = 1.0
    noise_s: float = 1.0
    prior: PriorWeights = field(default_factory=lambda: PriorWeights(root_velocity=0.0))
    uncertainty: bool = False

    def __post_init__(self):
        if self.window < 1 or self.iterations < 1 or self.lag < 0 or self.predict < 0:
            raise ValueError("window and iterations must be >= 1, lag and predict >= 0")
        if max(self.window, self.lag, self.predict) > MAX_WINDOW or self.iterations > 1000:
            raise ValueError(f"window, lag and predict must be at most {MAX_WINDOW} frames "
                             "and iterations at most 1000")
        if self.lag >= self.window:
            raise ValueError(f"lag {self.lag} needs a window of at least {self.lag + 1} "
                             f"frames, got {self.window}")
        if self.pose_prior < 0 or self.anchor_s <= 0 or self.noise_s <= 0:
            raise ValueError("pose_prior must be >= 0, anchor_s and noise_s > 0")


@dataclass(frozen=True, eq=False)
class _Linearisation:
    """The objective linearised at ``v`` (H + F, n), the ``num_history`` history frames then
    the window's F, all but the marker observations: the priors' majorisers (``priors``,
    fixed for the frame), the window's markers' points on the body (F, M, 3) and their
    Jacobian in each frame's variables (F, M, 3, n), and the priors' stacked residuals,
    Gauss-Newton matrix ((H + F) n, (H + F) n) and gradient ((H + F) n,); for a new frame,
    its markers' predictive covariance."""

    v: np.ndarray
    num_history: int
    priors: dict
    points: np.ndarray
    jac_v: np.ndarray
    prior_res: np.ndarray
    prior_normal: np.ndarray
    prior_gradient: np.ndarray
    #: (M, 3, 3) the body's share J P J^T of the newest markers' predictive covariance (`prepare`)
    predictive_m2: np.ndarray | None = None

    #: (damping, the priors' system with the history frames damped by it and eliminated):
    #: the window frames' Schur complement the markers add to in a solve (`_eliminated`; made
    #: in `prepare`, off the frame's latency; None where no solve starts here: `_commit`)
    elimination: tuple[float, Elimination] | None = None


@dataclass(frozen=True, eq=False)
class _Forward:
    """Window variables (F, n) and their forward kinematics: local and world joint
    transforms (F, J, ...)."""

    variables: np.ndarray
    rot_local: np.ndarray
    pos_local_m: np.ndarray
    rot_world: np.ndarray
    pos_world_m: np.ndarray

    @classmethod
    def of(cls, layout, variables, root_pos_world_m, heading_rad, y) -> "_Forward":
        rot_local = local_rotations(layout, heading_rad, y)
        pos_local = local_translations(layout, root_pos_world_m)
        rot_w, pos_w = forward_kinematics(layout.skeleton.parents, rot_local, pos_local)
        return cls(variables, rot_local, pos_local, rot_w, pos_w)

    def frame(self, k: int) -> tuple[np.ndarray, ...]:
        return self.rot_local[k], self.pos_local_m[k], self.rot_world[k], self.pos_world_m[k]


def lag_operator(transition: np.ndarray, num_frames: int) -> np.ndarray:
    """(F, dx, (m + F) dx): the innovations ``x_k - sum_i A_i x_{k-i}`` of F frames as a
    linear map of the states of the m frames before them and their own, in time order
    (transition (m, dx, dx))."""
    m, dx = len(transition), transition.shape[-1]
    op = np.zeros((num_frames, dx, m + num_frames, dx))
    for k in range(num_frames):
        op[k, :, m + k] = np.eye(dx)
        for i in range(1, m + 1):
            op[k, :, m + k - i] = -transition[i - 1]
    return op.reshape(num_frames, dx, (m + num_frames) * dx)


def second_differences(num_frames: int, num_history: int) -> np.ndarray:
    """(F, H + F): row k is ``x_k - 2 x_{k-1} + x_{k-2}`` of the F frames after H history
    frames, over all H + F in time order; with fewer than two history frames the terms
    before the first frame are left out."""
    size = num_history + num_frames
    full = np.eye(size) - 2 * np.eye(size, k=-1) + np.eye(size, k=-2)
    return full[num_history:]


class RecedingHorizon:
    """The live solver's state: the window's frames and the history's, and the history's
    prior."""

    @classmethod
    def for_marker_set(cls, model: StatisticalModel, skeleton: Skeleton, marker_set,
                       fps: float | None = None,
                       settings: HorizonSettings | None = None) -> "RecedingHorizon":
        """The live solver of a marker set (anything with ``joints`` and ``offsets_m``, as
        `runtime.marker_set.MarkerSet`) on ``skeleton``: at ``fps`` (default the model's) with
        ``settings`` (default `HorizonSettings`'s). The one way the commands and the
        benchmarks make it."""
        return cls(model, skeleton, marker_set.joints, marker_set.offsets_m,
                   model.fps if fps is None else fps,
                   HorizonSettings() if settings is None else settings)

    def __init__(self, model: StatisticalModel, skeleton: Skeleton, marker_joints: np.ndarray,
                 marker_offsets_m: np.ndarray, fps: float, settings: HorizonSettings):
        self.model, self.settings, self.fps = model, settings, float(fps)
        self.layout = output_layout(model, skeleton)
        warm_up()                     # the compiled kernels load now, not on the first frame
        self.marker_joints = np.asarray(marker_joints, dtype=np.int64)
        self.marker_offsets_m = np.asarray(marker_offsets_m, dtype=float)
        self.frame_size = NUM_GLOBAL + model.num_states
        self.transition = stabilised_transition(model.dynamics.transition)
        self._lag_operators: dict[int, np.ndarray] = {}            # per window length
        self._dyn_normals: dict[int, tuple] = {}                   # per window length
        self.variables = np.zeros((0, self.frame_size))            # (F, n) window frames
        self.targets = np.zeros((0, len(self.marker_joints), 3))  # (F, M, 3)
        #: (m, n) the committed frames the window's dynamics reach back to, solved with the
        #: window under `history_prior`, what the terms of all frames before the window said
        #: about them (marginalised: `_commit`); None before the first frame
        self.history: np.ndarray | None = None
        self.history_prior: GaussianPrior | None = None
        #: (H n, dx) the history's bias per unit of a style offset (`_style_bias`), None
        #: while the history is the padding before a take's first frame
        self._history_style_bias: np.ndarray | None = None
        self._recent = np.zeros((0, model.num_states))            # states for the anchor
        self._anchor_frames = max(1, int(round(settings.anchor_s * self.fps)))
        cal = model.calibration
        self._innovation_prior = cal.innovation_prior
        self._dyn_whiten = None
        if self._innovation_prior.num_components == 1:
            self._dyn_whiten = self._whitening(self._innovation_prior, np.ones((1, 1)),
                                               settings.prior.dynamics)
        #: 1 / sigma of the root's per-frame acceleration (position m, heading rad)
        self._root_sqrt_precision = root_acceleration_sqrt_precision(
            model, settings.prior.root_acceleration)
        #: the last frames' markers (m), for the markers' scales (`solver.marker_noise`)
        self._recent_markers_m: deque = deque(maxlen=max(
            MIN_NOISE_FRAMES, int(round(settings.noise_s * self.fps))))
        self.marker_sigma_m = np.full(len(self.marker_joints), DEFAULT_SIGMA_M)
        #: (F, M) each window frame's markers' inlier probabilities, taken as the frame
        #: arrives (`_inlier_probabilities`)
        self.inlier_probability = np.zeros((0, len(self.marker_joints)))
        #: per marker, the frames in a row it was seen and not taken in
        self._rejected_run = np.zeros(len(self.marker_joints), dtype=np.int64)
        #: per marker, the frames it is still taken in without judging (after `_reinitialise`
        #: moved its limb: the prediction still carries the old basin for a few frames)
        self._trusted = np.zeros(len(self.marker_joints), dtype=np.int64)
        self._readmit_frames = max(1, int(round(settings.noise_s * self.fps)))
        self.committed = 0
        #: history frames that stand in for frames before the first (copies of it): no root
        #: acceleration reaches back to them (the root's velocity is unknown, not zero), and
        #: no marker is judged an outlier while they are in (nothing predicts it yet)
        self._padding = 0
        self.resets = 0
        #: times `_reinitialise` moved the newest frame to another basin
        self.reinitialised = 0
        self._prepared: _Linearisation | None = None   # the next frame's, from `prepare`
        #: the last solve's linearisation and terms, whose Gauss-Newton matrix is the
        #: posterior's information (`joint_sigma_m`)
        self._posterior: tuple | None = None
        self._solved: tuple | None = None               # the last solve's (`_solve`)
        self._last_points: np.ndarray | None = None     # of the last `_marker_points`
        self._last_forward: _Forward | None = None      # of the last `_marker_points`
        self._emitted: tuple[PoseFeatures, np.ndarray] | None = None   # and its variables
        #: frames between the one `step` last emitted and the newest (``lag``, fewer early on)
        self.emitted_lag = 0

    @property
    def _states(self) -> slice:
        return frame_states(self.model.num_states)

    @property
    def _num_history(self) -> int:
        return 0 if self.history is None else len(self.history)

    # --- per frame -------------------------------------------------------------------------

    def step(self, markers_world_m: np.ndarray) -> PoseFeatures:
        """Take one frame of marker positions (M, 3), NaN = not seen; return the emitted pose
        (root position, heading and features of one frame, arrays of shape (1, ...))."""
        markers_world_m = np.asarray(markers_world_m, dtype=float)
        if self.history is None:
            self._take_noise(markers_world_m)
            self._only_frame(markers_world_m)
            self._start_afresh(self._best_start(self._start_candidates(markers_world_m))[1])
            return self._emit()
        self.prepare()                     # before the markers: as the live loop prepares
        prepared, self._prepared = self._prepared, None
        self._take_noise(markers_world_m)
        self.targets = np.concatenate([self.targets, markers_world_m[None]])
        self.inlier_probability = np.concatenate(
            [self.inlier_probability, self._inlier_probabilities(prepared)[None]])
        iterations = START_ITERATIONS if self._padding else self.settings.iterations
        solved = self._solve(prepared, iterations, check_lost=True)
        if solved is None or not np.all(np.isfinite(solved)):   # lost: afresh on this frame
            self.reset()
            self._recent_markers_m.pop()
            return self.step(markers_world_m)
        self.history, self.variables = solved[:len(self.history)], solved[len(self.history):]
        far = np.flatnonzero(self._rejected_run == REINIT_FRAMES)
        if len(far):
            self._reinitialise(markers_world_m, far)
        return self._emit()

    def _only_frame(self, markers_world_m: np.ndarray) -> None:
        """The markers (M, 3) as the only frame's, all taken in: a take's first."""
        self.inlier_probability = np.ones((1, len(self.marker_joints)))
        self.targets = markers_world_m[None]

    def _start_afresh(self, start: np.ndarray) -> None:
        """The take's first frame (`_only_frame`; or the first after a reset) solved from
        ``start`` (n,): the history is then copies of it (the padding before the take)."""
        self.variables = start[None]
        first_lin = self._linearise(self.variables, eliminate_at=INITIAL_DAMPING)
        self.variables = self._solve(first_lin, FIRST_FRAME_ITERATIONS)
        self.history = np.repeat(self.variables[:1], self.model.dynamics.order, axis=0)
        self.history_prior = self._padding_prior(self.variables[0])
        self._history_style_bias = None              # the padding: as biased as the prior
        self._padding = self.model.dynamics.order
        self._recent = self.variables[:1, self._states].copy()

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

    def _take_noise(self, markers_world_m: np.ndarray) -> None:
        """The new frame's markers into the track the markers' noise scales are measured
        on (`_measure_noise`)."""
        self._recent_markers_m.append(markers_world_m)

    def _measure_noise(self) -> None:
        """The markers' noise scales (`robust_sigma_m`) from their tracks up to the last
        frame, for the next one's weights and arrival test (`prepare`: off the frame's
        latency; a frame's own markers would move its scale by a thirtieth at most); a marker
        without enough of its track seen keeps its last scale."""
        sigma = robust_sigma_m(np.array(self._recent_markers_m))
        self.marker_sigma_m = np.where(np.isnan(sigma), self.marker_sigma_m, sigma)

    def _padding_prior(self, first: np.ndarray) -> GaussianPrior:
        """What is known of the m frames before a take's first, ``first`` (n,): their states
        are draws from the calibrated state density (its mean and covariance), their roots
        the first frame's (no term reaches them: `_root_rows`, so their scale is immaterial)."""
        mean_x, cov_x = self.model.calibration.state_prior.moments()
        n, m = self.frame_size, self.model.dynamics.order
        info = np.zeros((m, n, m, n))
        mean = np.repeat(first[None], m, axis=0)
        mean[:, self._states] = mean_x
        frames = np.arange(m)
        info[frames, :NUM_GLOBAL, frames, :NUM_GLOBAL] = np.eye(NUM_GLOBAL) / VAGUE_ROOT_SIGMA ** 2
        info[frames, self._states, frames, self._states] = np.linalg.inv(cov_x)
        return GaussianPrior.of_information(info.reshape(m * n, m * n), mean)

    def _predictive_covariance(self, lin: "_Linearisation") -> np.ndarray:
        """(M, 3, 3) ``J P J^T``, the newest frame's markers' covariance from the body, P the
        warm start's posterior covariance of the newest frame given the history's prior, the
        priors and the window's older markers: all that is known before the markers arrive
        (`prepare`)."""
        n = lin.v.shape[1]
        older = self._marker_weights()["marker_weights"]                  # (F - 1, M)
        exact = self._eliminated(lin, 0.0)
        normal = _with_marker_blocks(exact.normal, self._weighted_jacobian(lin, older), 0)
        cov = dense_frame_covariance(normal, len(lin.v) - lin.num_history - 1, n)
        jac = lin.jac_v[-1]                                                  # (M, 3, n)
        return np.einsum("man,nk,mbk->mab", jac, cov, jac)

    def _inlier_probabilities(self, lin: "_Linearisation") -> np.ndarray:
        """(M,) each newest marker's probability of being a measurement of its point rather
        than a swap or a ghost (`solver.marker_noise.inlier_probability`), from its
        prediction error (observed against the warm start's position) under the predictive
        covariance (`_predictive_covariance`). When most markers fail it, the body is off,
        not the markers: all are taken in. A marker that has failed it in every frame it was
        seen in for ``noise_s`` seconds is taken in again: a swap or ghost lasts a frame or a
        few, a marker the body keeps missing is the body's error (it lost the marker and
        drifted)."""
        if self._padding:          # no dynamics reach the newest frame yet: no prediction
            return np.ones(len(self.marker_joints))
        error = self.targets[-1] - lin.points[-1]
        seen = ~np.any(np.isnan(error), axis=1)
        prob = np.zeros(len(error))
        predictive = lin.predictive_m2 + isotropic(self.marker_sigma_m)
        prob[seen] = inlier_probability(error[seen], predictive[seen])
        if seen.any() and _median(prob[seen]) < 0.5:
            prob[seen] = 1.0
        trusted = self._trusted > 0
        prob[trusted & seen] = 1.0
        self._trusted = np.maximum(self._trusted - 1, 0)
        self._rejected_run = np.where(seen & (prob < 0.5), self._rejected_run + 1,
                                      np.where(seen, 0, self._rejected_run))
        back = self._rejected_run >= self._readmit_frames
        prob[back], self._rejected_run[back] = 1.0, 0
        return prob

    def prepare(self) -> None:
        """Do the next frame's work that needs no markers: shift the window (commit the frame
        that leaves it, warm-start the new one) and linearise the objective there (the
        markers' Jacobian, the priors' majorisers and their part of the normal equations).
        `step` calls it when it has not been called; the live loop calls it while it waits
        for the next frame, off the latency path. The result is the same either way; calling
        it twice, or before the first frame, does nothing."""
        if self.history is None or self._prepared is not None:
            return
        self._measure_noise()
        self.variables = np.concatenate([self.variables, self._warm_start()[None]])
        if len(self.variables) > self.settings.window:
            self._commit()
        lin = self._linearise(self._known(), eliminate_at=INITIAL_DAMPING)
        if not self._padding:
            lin = replace(lin, predictive_m2=self._predictive_covariance(lin))
        self._prepared = lin

    def reset(self) -> None:
        """Forget the window and the history: the next frame starts afresh."""
        self.variables = np.zeros((0, self.frame_size))
        self.targets = np.zeros((0, len(self.marker_joints), 3))
        self.history, self.history_prior = None, None
        self._recent = np.zeros((0, self.model.num_states))
        self._prepared = None
        self.inlier_probability = np.zeros((0, len(self.marker_joints)))
        self._rejected_run[:] = 0
        self._trusted[:] = 0
        self.resets += 1

    def _commit(self) -> None:
        """The oldest window frame joins the history, and the oldest history frame leaves it:
        the history's prior becomes the marginal, over the new history, of the old prior and
        the leaving window frame's terms (its markers, pose prior, dynamics and root), taken
        at the last solve's estimate with its majorisers, marker weights and markers'
        Jacobian (`solver.marginal`). The terms of the frames still in the window stay out of
        it: they are taken afresh at every solve."""
        committed = self.variables[:1]
        u = np.concatenate([self.history, committed])
        solved_priors, points, jac_v = self._solved
        priors = {name: tuple(a[:1] for a in term) for name, term in solved_priors.items()}
        lin = self._linearise(u, priors, (points[:1], jac_v[:1]))
        _, normal, gradient = self._normal_equations(lin, {**priors, **self._committed_markers()})
        if self._padding:      # its markers stay out: its root is as vague as the padding's
            at = len(self.history) * self.frame_size
            normal[at:at + NUM_GLOBAL, at:at + NUM_GLOBAL] += np.eye(NUM_GLOBAL) / \
                VAGUE_ROOT_SIGMA ** 2
        if self._tracks_style:
            bias, _ = self._style_bias(normal, normal - lin.prior_normal, len(self.history))
            self._history_style_bias = bias[self.frame_size:]
        self.history_prior = marginalised(normal, gradient, u, self.frame_size)
        self.history = u[1:]
        self._padding = max(0, self._padding - 1)
        self._recent = np.concatenate([self._recent, committed[:, self._states]]
                                      )[-self._anchor_frames:]
        self.variables, self.targets = self.variables[1:], self.targets[1:]
        self.inlier_probability = self.inlier_probability[1:]
        self.committed += 1

    def _committed_markers(self) -> dict:
        """The leaving frame's markers as they join the history's prior, weighted as in the
        solves (their probabilities of being measurements, judged as the frame arrived). The
        markers of a frame that arrived while the history was still the padding before the
        take's first frame were never judged (nothing predicted them: `_inlier_probabilities`)
        and stay out of the history: a wrong first fit (a swap, a ghost, an ambiguous
        pose) is then forgotten as soon as the frames after it leave the window."""
        markers = self._marker_weights(1)
        if self._padding:
            markers["marker_weights"] = np.zeros_like(markers["marker_weights"])
        return markers

    def _known(self) -> np.ndarray:
        """(H + F, n) the history frames, then the window's: what a solve solves for."""
        if self.history is None:
            return self.variables
        return np.concatenate([self.history, self.variables])

    def _anchor(self) -> np.ndarray:
        return self._recent.mean(axis=0)

    def _warm_start(self) -> np.ndarray:
        """The new frame's initial variables: constant velocity for the root, the dynamics
        for the states."""
        known = self._known()
        v = known[-1].copy()
        v[:NUM_GLOBAL] = 2 * known[-1, :NUM_GLOBAL] - known[-2, :NUM_GLOBAL]
        v[self._states] = self._extrapolate(known[:, self._states], 1)
        return v

    def _extrapolate(self, states: np.ndarray, steps: int) -> np.ndarray:
        """The state ``steps`` frames after the last of ``states`` (T >= m, dx) under the
        dynamics without controls, about the anchor."""
        transition = self.transition
        m = len(transition)
        mu = self._anchor()
        x = list(states[-m:] - mu)
        for _ in range(steps):
            x.append(sum(transition[i - 1] @ x[-i] for i in range(1, m + 1)))
        return mu + x[-1]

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

    def _emit(self) -> PoseFeatures:
        s = self.settings
        known = self._known() if self.history is not None else self.variables
        at = len(known) - 1 - min(s.lag, len(self.variables) - 1)
        self.emitted_lag = len(known) - 1 - at
        out = known[at].copy()
        if s.predict:
            velocity = known[at, :NUM_GLOBAL] - known[max(at - 1, 0), :NUM_GLOBAL]
            out[:NUM_GLOBAL] += s.predict * velocity
            out[self._states] = self._extrapolate(known[:at + 1, self._states], s.predict)
        y = self.model.pca.features_from_states(out[None, self._states])
        pose = PoseFeatures(out[None, FRAME_POS], out[None, FRAME_HEADING], y)
        self._emitted = (pose, out)
        return pose

    # --- the window's objective -------------------------------------------------------------

    def _solve(self, lin: "_Linearisation", iterations: int, check_lost: bool = False
               ) -> np.ndarray | None:
        """Levenberg-Marquardt on the history and window frames from the linearisation
        ``lin`` (at the warm start), the history eliminated (`_eliminated`); a step is kept
        only if the objective (with the iteration's marker weights and the frame's mixture
        responsibilities) falls, and the solve ends when a step lowers it by less than
        `CONVERGED_DECREASE`. Returns the frames (H + F, n). With ``check_lost``, None when
        the newest frame's markers lie `RESET_DISTANCE_M` (median) from its warm start: the
        body is lost."""
        v, points = lin.v, lin.points
        damping = INITIAL_DAMPING
        for iteration in range(iterations):
            if iteration > 0:
                lin = self._linearise(v, lin.priors, eliminate_at=damping)
                points = lin.points
            if check_lost and iteration == 0:
                err = np.linalg.norm(lin.points[-1] - self.targets[-1], axis=-1)
                seen = ~np.isnan(err)
                if seen.any() and _median(err[seen]) > RESET_DISTANCE_M:
                    return None
            terms = {**lin.priors, **self._marker_weights()}
            r_m, jac_w, marker_gradient = self._marker_equations(lin, terms)
            cost = float(r_m.ravel() @ r_m.ravel() + lin.prior_res @ lin.prior_res)
            window = slice(lin.num_history * v.shape[1], None)
            diagonal = np.maximum(np.diag(lin.prior_normal)[window]
                                  + np.sum(jac_w * jac_w, axis=1).ravel(), 1e-9)
            for _ in range(MAX_DAMPING_TRIALS):
                elimination = self._eliminated(lin, damping)
                lhs = _with_marker_blocks(elimination.normal, jac_w, 0)
                lhs[np.diag_indices_from(lhs)] += damping * diagonal
                step = -_solve_positive_definite(lhs, elimination.gradient + marker_gradient)
                trial = v + np.concatenate([elimination.dropped_step(step), step]
                                           ).reshape(v.shape)
                trial_res = self._residuals(trial, terms)
                trial_cost = float(trial_res @ trial_res)
                if trial_cost < cost:
                    v, points = trial, self._last_points
                    damping = max(damping / 3.0, 1e-9)
                    break
                damping *= DAMPING_GROWTH
            else:
                break                                   # no step lowers it: converged
            if cost - trial_cost < CONVERGED_DECREASE:
                break
        self._posterior = lin, terms
        #: the majorisers, and the markers' points at the solution and Jacobian (at the last
        #: linearisation), for the frame that leaves the window next (`_commit`)
        self._solved = lin.priors, points, lin.jac_v
        return v

    def joint_sigma_m(self, back: int = 0) -> np.ndarray:
        """(J,) the posterior scale (m) of each joint's world position in the window's frame
        ``back`` frames before the newest (`solver.posterior`), from the Gauss-Newton
        Hessian of the last solve, the history's uncertainty included (`history_prior`), and
        the bias a take's style leaves where only the prior sees the pose. The frame
        ``emitted_lag`` back is the one `step` gave out; `trailing` gives the ones after it."""
        f_count, n = self.variables.shape
        k = f_count - 1 - back
        if not 0 <= k < f_count:
            raise ValueError(f"no frame {back} back in a window of {f_count}")
        lin, terms = self._posterior
        _, normal, _ = self._normal_equations(lin, terms)
        bias, solve = self._style_bias(normal, normal - lin.prior_normal, lin.num_history)
        rows = slice((lin.num_history + k) * n, (lin.num_history + k + 1) * n)
        select = np.zeros((len(normal), n))
        select[rows] = np.eye(n)
        cov_v = solve(select)[rows]
        if bias is not None:
            cov_v = with_style(cov_v, bias[rows], self.model.calibration.style_covariance)
        return joint_position_sigma_m(self.layout, self.model.pca, self.variables[k:k + 1],
                                      cov_v[None])[0]

    @property
    def _tracks_style(self) -> bool:
        """The style's bias is tracked: asked for (`HorizonSettings.uncertainty`), and the
        model has a style covariance (`Calibration.style_covariance`)."""
        return (self.settings.uncertainty
                and self.model.calibration.style_covariance is not None)

    def _style_bias(self, normal: np.ndarray, data_normal: np.ndarray, num_history: int
                    ) -> tuple[np.ndarray | None, object]:
        """The bias map G (rows of ``normal``, dx) of a style offset (`solver.posterior`):
        ``data_normal`` the markers' part of ``normal``, the first ``num_history`` frames the
        history's, with its prior (`history_prior`) and its own bias map; and the solve by
        ``normal`` it used. G is None unless the style is tracked (`_tracks_style`)."""
        factor = cho_factor(normal + 1e-12 * np.eye(len(normal)), check_finite=False)

        def solve(rhs):
            return cho_solve(factor, rhs, check_finite=False)

        if not self._tracks_style:
            return None, solve
        style = self.model.calibration.style_covariance
        n = self.frame_size
        offset = state_offset_map(len(normal) // n, n, len(style))
        rhs = data_normal @ offset
        h = num_history * n
        if h:
            history_bias = (-offset[:h] if self._history_style_bias is None
                            else self._history_style_bias)
            rhs[:h] += self.history_prior.information @ (offset[:h] + history_bias)
        return style_bias(solve, rhs, offset), solve

    def _marker_weights(self, count: int | None = None) -> dict:
        """The markers' observations (m) and weights (per m^2) of the window's first
        ``count`` frames (all by default): each frame's markers' inlier probabilities (taken
        as the frame arrived) over their noise variance (`solver.marker_noise`); NaN markers
        drop out; a frame without probabilities yet (the newest, before they are taken)
        counts as inliers."""
        targets = self.targets[:count]
        seen = ~np.any(np.isnan(targets), axis=-1)                          # (F, M)
        prob = np.ones(seen.shape)
        known = min(len(prob), len(self.inlier_probability))
        prob[:known] = self.inlier_probability[:known]
        weights = prob / (self.marker_sigma_m ** 2)
        return {"seen": seen, "marker_weights": np.where(seen, weights, 0.0),
                "targets": np.nan_to_num(targets)}

    def _prior_terms(self, u: np.ndarray) -> dict:
        """The dynamics' whitening and the pose prior's majoriser of the window frames of u
        (H + F, n), with the mixtures' responsibilities taken at u and fixed for the frame's
        iterations (each step that lowers this majoriser lowers the objective: Jensen, as in
        `solver.objective`)."""
        model, s = self.model, self.settings
        terms = {}
        f_count = len(u) - self._num_history
        if self.history is not None:             # not on the first frame
            if self._dyn_whiten is not None:
                whiten, target = self._dyn_whiten
                whiten = np.broadcast_to(whiten, (f_count,) + whiten.shape[1:])
                target = np.broadcast_to(target, (f_count,) + target.shape[1:])
            else:
                resp = self._innovation_prior.responsibilities(self._innovations(u))
                whiten, target = self._whitening(self._innovation_prior, resp,
                                                 s.prior.dynamics)
            terms["dyn"] = (whiten, target)
        # a take's first frame has no history: it is an initial state, whose density is the
        # state density (paper Eq. 13), whatever weight the later frames give it
        weight = s.pose_prior if self.history is not None else 1.0
        if weight > 0:
            x = u[self._num_history:, self._states]
            prior = model.calibration.state_prior
            terms["pose"] = mixture_whitening(prior, prior.responsibilities(x), weight)
        return terms

    @staticmethod
    def _whitening(gmm, resp: np.ndarray, weight: float) -> tuple[np.ndarray, np.ndarray]:
        """A mixture majorised at resp (G, K) as the residual ``whiten @ z - target``."""
        whiten, centre = mixture_whitening(gmm, resp, weight)
        return whiten, (whiten @ centre[..., None])[..., 0]

    def _marker_jacobian(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The markers' solved positions (F, M, 3) and their Jacobian (F, M, 3, 4 + dy)."""
        y = self.model.pca.features_from_states(v[:, self._states])
        return pose_point_jacobian(self.layout, v[:, FRAME_POS], v[:, FRAME_HEADING], y,
                                   self.marker_joints, self.marker_offsets_m)

    def _marker_points(self, v: np.ndarray, keep: bool = True) -> np.ndarray:
        """The markers' positions (F, M, 3) on the bodies of v; with ``keep`` the forward
        kinematics is kept for `transforms` (the accepted step's is the emitted pose's)."""
        y = self.model.pca.features_from_states(v[:, self._states])
        forward = _Forward.of(self.layout, v, v[:, FRAME_POS], v[:, FRAME_HEADING], y)
        points = points_world(forward.rot_world, forward.pos_world_m, self.marker_joints,
                              self.marker_offsets_m)
        if keep:
            self._last_forward, self._last_points = forward, points
        return points

    def trailing(self) -> list[PoseFeatures]:
        """The frames after the one `step` last emitted, oldest first, as the window holds
        them now (no prediction): the ``emitted_lag`` newest frames, which a take's end still
        owes its output when ``lag`` > 0."""
        if self.history is None or not self.emitted_lag:
            return []
        rows = self.variables[len(self.variables) - self.emitted_lag:]
        y = self.model.pca.features_from_states(rows[:, self._states])
        return [PoseFeatures(rows[k:k + 1, FRAME_POS], rows[k:k + 1, FRAME_HEADING],
                             y[k:k + 1]) for k in range(len(rows))]

    def newest_markers_world_m(self) -> np.ndarray | None:
        """(M, 3) the markers on the body of the newest frame solved (not the emitted one when
        ``lag`` > 0): what a labeller predicting the next frame needs; None before the first."""
        if self.history is None:
            return None
        forward = self._last_forward          # the solve's last trial: usually this frame's
        if forward is None or not np.array_equal(forward.variables[-1], self.variables[-1]):
            v = self.variables[-1:]
            y = self.model.pca.features_from_states(v[:, self._states])
            forward = _Forward.of(self.layout, v, v[:, FRAME_POS], v[:, FRAME_HEADING], y)
        return points_world(forward.rot_world[-1:], forward.pos_world_m[-1:],
                            self.marker_joints, self.marker_offsets_m)[0]

    def transforms(self, pose: PoseFeatures) -> tuple[np.ndarray, ...]:
        """Local rotations (J, 3, 3) and translations (J, 3) and world rotations and positions
        of one pose (one frame) on the output skeleton. For the pose `step` just returned,
        the forward kinematics of the solve's last trial is reused when that trial holds the
        pose (an accepted step, no prediction), so the live loop's pose conversion usually
        costs nothing."""
        forward, emitted = self._last_forward, self._emitted
        if forward is not None and emitted is not None and emitted[0] is pose:
            hit = np.flatnonzero(np.all(forward.variables == emitted[1], axis=1))
            if len(hit):
                return forward.frame(int(hit[-1]))
        return _Forward.of(self.layout, None, pose.root_pos_world_m, pose.heading_rad,
                           pose.y).frame(0)

    def _dynamics_jacobian(self, whiten: np.ndarray, f_count: int
                           ) -> tuple[np.ndarray, np.ndarray]:
        """The dynamics residuals' Jacobian in the history's and window's states (F dx,
        (m + F) dx): the frames' whitening times `lag_operator`, and its Gauss-Newton block
        (m + F, dx, m + F, dx). With a one-component innovation density the whitening is the
        same at every frame, so both are the same for every window of F frames and are made
        once."""
        shared = self._dyn_whiten is not None
        key = f_count
        if shared and key in self._dyn_normals:
            return self._dyn_normals[key]
        dx = self.model.num_states
        size = len(self.history) + f_count
        jac = (whiten @ self._lag_operator(f_count)).reshape(f_count * dx, size * dx)
        out = jac, (jac.T @ jac).reshape(size, dx, size, dx)
        if shared:
            self._dyn_normals[key] = out
        return out

    def _lag_operator(self, num_frames: int) -> np.ndarray:
        if num_frames not in self._lag_operators:
            self._lag_operators[num_frames] = lag_operator(self.transition, num_frames)
        return self._lag_operators[num_frames]

    def _innovations(self, u: np.ndarray) -> np.ndarray:
        """z_t (F, dx) of every window frame of u (m + F, n), about the anchor."""
        x = u[:, self._states] - self._anchor()
        return self._lag_operator(len(u) - len(self.history)) @ x.ravel()

    def _root_acceleration(self, u: np.ndarray) -> np.ndarray:
        """(F, 4) the window frames' whitened root accelerations, u (m + F, n)."""
        root = u[:, :NUM_GLOBAL]
        f_count = len(u) - len(self.history)
        accel = (root[2:] - 2 * root[1:-1] + root[:-2])[-f_count:]
        return self._root_rows(f_count)[:, None] * self._root_sqrt_precision * accel

    def _root_rows(self, f_count: int) -> np.ndarray:
        """(F,) 1 for the window frames whose root acceleration involves no padding, else 0."""
        return (np.arange(f_count) + len(self.history) - 2 >= self._padding).astype(float)

    @staticmethod
    def _marker_residuals(points: np.ndarray, terms: dict) -> np.ndarray:
        """The markers' weighted residuals (F, 3 M) at their solved positions ``points``."""
        root_w = np.sqrt(terms["marker_weights"])[..., None]
        return np.where(terms["seen"][..., None], root_w * (points - terms["targets"]),
                        0.0).reshape(len(points), -1)

    def _prior_blocks(self, u: np.ndarray, terms: dict) -> dict[str, np.ndarray]:
        """The priors' residuals at u (H + F, n): per window frame (F, r), dynamics, pose
        prior, root acceleration, and the history's prior (the terms that apply)."""
        blocks = {}
        h = self._num_history
        if "dyn" in terms:
            whiten, target = terms["dyn"]
            blocks["dyn"] = (whiten @ self._innovations(u)[..., None])[..., 0] - target
        if "pose" in terms:
            pw, centre = terms["pose"]
            blocks["pose"] = (pw @ (u[h:, self._states] - centre)[..., None])[..., 0]
        if h:
            blocks["root"] = self._root_acceleration(u)
            blocks["history"] = self.history_prior.residuals(u[:h])
        return blocks

    def _residuals(self, u: np.ndarray, terms: dict) -> np.ndarray:
        """All the residuals at u (H + F, n), stacked: markers, then `_prior_blocks` in
        order."""
        blocks = [self._marker_residuals(self._marker_points(u[self._num_history:]), terms),
                  *self._prior_blocks(u, terms).values()]
        return np.concatenate([b.ravel() for b in blocks])

    def _linearise(self, u: np.ndarray, priors: dict | None = None,
                   markers: tuple[np.ndarray, np.ndarray] | None = None,
                   eliminate_at: float | None = None) -> "_Linearisation":
        """The objective's linearisation at u (H + F, n) that needs no marker observations:
        the window's markers' points and Jacobian (F, M, 3) and (F, M, 3, n) (computed
        unless given), and the priors' residuals, Gauss-Newton matrix and gradient (with the
        priors' majorisers taken at u unless given)."""
        if priors is None:
            priors = self._prior_terms(u)
        h = self._num_history
        n = u.shape[1]
        if markers is None:
            points, jac_q = self._marker_jacobian(u[h:])
            jac_v = np.empty(jac_q.shape[:-1] + (n,))                       # (F, M, 3, n)
            jac_v[..., :NUM_GLOBAL] = jac_q[..., :NUM_GLOBAL]
            jac_v[..., NUM_GLOBAL:] = jac_q[..., NUM_GLOBAL:] @ self.model.pca.basis
        else:
            points, jac_v = markers
        blocks = self._prior_blocks(u, priors)
        normal, gradient = self._prior_normal_equations(u, priors, blocks)
        res = np.concatenate([b.ravel() for b in blocks.values()]) if blocks else np.zeros(0)
        lin = _Linearisation(u, h, priors, points, jac_v, res, normal, gradient)
        if eliminate_at is None:
            return lin
        return replace(lin, elimination=(eliminate_at, self._eliminated(lin, eliminate_at)))

    @staticmethod
    def _eliminated(lin: "_Linearisation", damping: float) -> Elimination:
        """The priors' system of ``lin`` with the history frames' diagonal damped by
        ``damping`` times itself (Levenberg-Marquardt, as the window's in `_solve`) and the
        history frames eliminated (`solver.marginal.eliminated`); ``lin.elimination`` when
        made at this damping."""
        if lin.elimination is not None and lin.elimination[0] == damping:
            return lin.elimination[1]
        drop = lin.num_history * lin.v.shape[1]
        normal = lin.prior_normal
        if damping:
            normal = normal.copy()
            history = np.arange(drop)
            normal[history, history] += damping * np.maximum(normal[history, history], 1e-9)
        return eliminated(normal, lin.prior_gradient, drop)

    def _normal_equations(self, lin: "_Linearisation", terms: dict
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residuals r, Gauss-Newton matrix J^T J ((H + F) n, (H + F) n) and gradient J^T r of
        the history and window frames: the markers' per-frame blocks, with this iteration's
        weights, added to the priors' part prepared in ``lin``."""
        r_m, jac_w, marker_gradient = self._marker_equations(lin, terms)
        gradient = lin.prior_gradient.copy()
        gradient[lin.num_history * lin.v.shape[1]:] += marker_gradient
        normal = _with_marker_blocks(lin.prior_normal, jac_w, lin.num_history)
        return np.concatenate([r_m.ravel(), lin.prior_res]), normal, gradient

    def _marker_equations(self, lin: "_Linearisation", terms: dict
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The markers' weighted residuals (F, 3 M), weighted Jacobian (F, 3 M, n) and
        gradient (F n,) in the window frames' variables."""
        r_m = self._marker_residuals(lin.points, terms)
        jac_w = self._weighted_jacobian(lin, terms["marker_weights"])
        return r_m, jac_w, np.einsum("kra,kr->ka", jac_w, r_m).ravel()

    @staticmethod
    def _weighted_jacobian(lin: "_Linearisation", weights: np.ndarray) -> np.ndarray:
        """The markers' Jacobian (F', 3 M, n) of the window's first F' frames, each marker's
        rows times the square root of its weight (F', M)."""
        n = lin.v.shape[1]
        if not len(weights):
            return np.zeros((0, 0, n))
        return (lin.jac_v[:len(weights)] * np.sqrt(weights)[..., None, None]).reshape(
            len(weights), -1, n)

    def _prior_normal_equations(self, u: np.ndarray, terms: dict, blocks: dict
                                ) -> tuple[np.ndarray, np.ndarray]:
        """The priors' Gauss-Newton matrix ((H + F) n, (H + F) n) and gradient ((H + F) n,)
        from their residual ``blocks`` at u (H + F, n), term by term: the pose prior's blocks
        are per window frame, frame k's dynamics residual touches frames k-m..k and its root
        residual k-2..k, and the history's prior the H history frames. The dynamics'
        Jacobian is the frames' whitening times `lag_operator`, one dense product."""
        size, n = u.shape
        h = self._num_history
        f_count = size - h
        states = self._states
        normal = np.zeros((size, n, size, n))
        gradient = np.zeros((size, n))
        if "dyn" in terms:
            whiten, _ = terms["dyn"]
            dx = self.model.num_states
            jac, jtj = self._dynamics_jacobian(whiten, f_count)
            normal[:, states, :, states] += jtj
            gradient[:, states] += (jac.T @ blocks["dyn"].ravel()).reshape(size, dx)
        if "pose" in terms:
            pw, _ = terms["pose"]
            frames = h + np.arange(f_count)
            normal[frames, states, frames, states] += np.swapaxes(pw, -1, -2) @ pw
            gradient[h:, states] += np.einsum("kba,kb->ka", pw, blocks["pose"])
        if h:
            diff = self._root_rows(f_count)[:, None] * second_differences(f_count, h)
            w = self._root_sqrt_precision                                   # (4,)
            gradient[:, :NUM_GLOBAL] += diff.T @ blocks["root"] * w
            normal[:, :NUM_GLOBAL, :, :NUM_GLOBAL] += \
                (diff.T @ diff)[:, None, :, None] * np.diag(w * w)[None, :, None, :]
            prior = self.history_prior
            normal[:h, :, :h, :] += prior.information.reshape(h, n, h, n)
            gradient[:h] += (prior.sqrt_information.T @ blocks["history"]).reshape(h, n)
        return normal.reshape(size * n, size * n), gradient.reshape(size * n)


class AlignedOutput:
    """Each frame's pose once, in order, from a horizon with any ``lag``.

    With ``lag`` L the horizon's pose at frame t is frame t - L's (`RecedingHorizon.emitted_lag`
    frames before the newest); early in a take it depicts a frame already given out, and after
    the horizon resets, a frame later than the next one owed. `covered` takes each step's
    frame (any token: a marker frame, an index) and pose and returns the (frame, pose) pairs
    it newly covers: none while it depicts a frame already out, else every frame owed up to
    the one it depicts (any a reset skipped held at this pose). `finish` gives the take's last
    frames as the window holds them (`RecedingHorizon.trailing`). With L = 0 each frame comes
    out with its own pose as it is solved.
    """

    def __init__(self, horizon: RecedingHorizon):
        self.horizon = horizon
        self._owed: deque = deque()              # frames stepped but not yet given out

    def covered(self, frame, pose: PoseFeatures) -> list[tuple[object, PoseFeatures]]:
        self._owed.append(frame)
        depicted = len(self._owed) - 1 - self.horizon.emitted_lag
        return [(self._owed.popleft(), pose) for _ in range(depicted + 1)]

    def finish(self) -> list[tuple[object, PoseFeatures]]:
        """The frames still owed (at most the lag's), with the window's last estimates."""
        trailing = self.horizon.trailing()
        out = list(zip(self._owed, trailing[len(trailing) - len(self._owed):]))
        self._owed.clear()
        return out


def _with_marker_blocks(normal: np.ndarray, jac_w: np.ndarray, first: int) -> np.ndarray:
    """A copy of the Gauss-Newton matrix ``normal`` with each frame's weighted marker
    Jacobian (F', 3 M, n) added as its block, frames from ``first`` on."""
    out = normal.copy()
    n = jac_w.shape[-1]
    for k, block in enumerate(jac_w, start=first):
        out[k * n:(k + 1) * n, k * n:(k + 1) * n] += block.T @ block
    return out


def _median(values: np.ndarray) -> float:
    """The median of a few values (1-D, no NaN), without `numpy.median`'s per-call cost."""
    ordered = np.sort(values)
    return 0.5 * float(ordered[(len(ordered) - 1) // 2] + ordered[len(ordered) // 2])


def _solve_positive_definite(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``matrix^-1 rhs`` for a symmetric positive-definite matrix, by LAPACK's Cholesky
    (potrf/potrs) without scipy's wrappers' per-call checks; LinAlgError if it is not
    positive definite."""
    factor, info = dpotrf(matrix, lower=False, clean=False)
    if info != 0:
        raise np.linalg.LinAlgError(f"the Levenberg-Marquardt system is not positive definite "
                                    f"(potrf info {info})")
    solution, info = dpotrs(factor, rhs, lower=False)
    return solution
