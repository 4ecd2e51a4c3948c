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
``t - lag``, optionally extrapolated ``predict`` frames ahead. A marker may also arrive as
an observation other than a point, with its own information (a merged blob's rays:
`capture.ray_observation`; `step`'s ``information_m2``). All of this up to the markers
is known before the frame arrives: `RecedingHorizon.prepare` shifts the window (the
marginalisation), warm-starts and linearises there (markers' Jacobian, priors' majorisers and
normal equations), and `step` adds the markers' part, so a caller with idle time between
frames (the live loop) takes it off the frame's latency; `step` prepares itself otherwise.

The terms, their linearisation and the window's solve are `solver.horizon_equations`; the
starts and re-initialisations `solver.horizon_starts`; the markers' noise, the arrival test
and the posterior `solver.horizon_judgement`. `AlignedOutput` (`solver.aligned_output`) gives
each frame's pose once, whatever the lag.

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

from solver.aligned_output import AlignedOutput
from solver.horizon_equations import (INITIAL_DAMPING, Forward, Linearisation, WindowEquations,
                                      lag_operator, second_differences)
from solver.horizon_judgement import MarkerJudgement
from solver.horizon_starts import FIRST_FRAME_ITERATIONS, REINIT_FRAMES, StartSearch
from solver.kernels import warm_up
from solver.kinematics import points_world
from solver.marginal import GaussianPrior, marginalised
from solver.marker_noise import DEFAULT_SIGMA_M, observation_whitening
from solver.model import StatisticalModel, stabilised_transition
from solver.objective import (FRAME_HEADING, FRAME_POS, PriorWeights, frame_states,
                              root_acceleration_sqrt_precision)
from solver.pose import NUM_GLOBAL, PoseFeatures
from solver.skeleton import Skeleton
from solver.synthesis import output_layout

__all__ = ["RecedingHorizon", "HorizonSettings", "AlignedOutput", "lag_operator",
           "second_differences", "REINIT_FRAMES", "DEFAULT_WINDOW", "MAX_WINDOW"]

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
#: Gauss-Newton iterations for the frames after a take's first while the history is still
#: the padding before it (`solver.horizon_starts.FIRST_FRAME_ITERATIONS` says why 8).
START_ITERATIONS = 8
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


class RecedingHorizon(StartSearch, MarkerJudgement, WindowEquations):
    """The live solver's state: the window's frames and the history's, and the history's
    prior."""

    @classmethod
    def for_marker_set(cls, model: StatisticalModel, skeleton: Skeleton, marker_set,
                       fps: float | None = None,
                       settings: HorizonSettings | None = None) -> "RecedingHorizon":
        """The live solver of a marker set (anything with ``joints`` and ``offsets_m``, as
        `runtime.types.marker_set.MarkerSet`) on ``skeleton``: at ``fps`` (default the model's) with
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
        #: (F, M, 3, 3) the whitening of the markers observed other than as points (`step`'s
        #: ``information_m2``), NaN for the points, whose scale is their measured noise
        self.target_whitening = np.zeros((0, len(self.marker_joints), 3, 3))
        #: the newest frame's observations' whitening and arrival-test covariance (M, 3, 3)
        #: each, NaN for its points (`_arriving_observations`)
        self._arriving = self._arriving_observations(None)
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
        self._prepared: Linearisation | None = None   # the next frame's, from `prepare`
        #: the last solve's linearisation and terms, whose Gauss-Newton matrix is the
        #: posterior's information (`joint_sigma_m`)
        self._posterior: tuple | None = None
        self._solved: tuple | None = None               # the last solve's (`_solve`)
        self._last_points: np.ndarray | None = None     # of the last `_marker_points`
        self._last_forward: Forward | None = None      # of the last `_marker_points`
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

    def step(self, markers_world_m: np.ndarray, information_m2: np.ndarray | None = None
             ) -> PoseFeatures:
        """Take one frame of marker positions (M, 3), NaN = not seen; return the emitted pose
        (root position, heading and features of one frame, arrays of shape (1, ...)).

        ``information_m2`` (M, 3, 3), 1/m², or None: the markers observed other than as
        points, each row a Gaussian's information about the marker (a merged blob's ray:
        rank 2, nothing known along it), and its ``markers_world_m`` row a point of that
        Gaussian's (on the ray; the one nearest the body's prediction keeps the arrival
        test's error across it); NaN rows are points, weighted by their measured noise
        (`solver.marker_noise`). An observation weighs its marker by its own information
        alone, is judged on arrival under its own covariance (vague along what it does not
        see: `solver.marker_noise.observation_whitening`) and stays out of the noise scales
        and the start searches. ValueError for a malformed one."""
        markers_world_m = np.asarray(markers_world_m, dtype=float)
        self._arriving = self._arriving_observations(information_m2, markers_world_m)
        observed = ~np.isnan(self._arriving[0][:, 0, 0])
        points = np.where(observed[:, None], np.nan, markers_world_m)   # the points alone
        if self.history is None:
            self._take_noise(points)
            self._only_frame(markers_world_m)
            self._start_afresh(self._best_start(self._start_candidates(points))[1])
            return self._emit()
        self.prepare()                     # before the markers: as the live loop prepares
        prepared, self._prepared = self._prepared, None
        self._take_noise(points)
        self.targets = np.concatenate([self.targets, markers_world_m[None]])
        self.target_whitening = np.concatenate([self.target_whitening,
                                                self._arriving[0][None]])
        self.inlier_probability = np.concatenate(
            [self.inlier_probability, self._inlier_probabilities(prepared)[None]])
        iterations = START_ITERATIONS if self._padding else self.settings.iterations
        solved = self._solve(prepared, iterations, check_lost=True)
        if solved is None or not np.all(np.isfinite(solved)):   # lost: afresh on this frame
            self.reset()
            self._recent_markers_m.pop()
            return self.step(markers_world_m, information_m2)
        self.history, self.variables = solved[:len(self.history)], solved[len(self.history):]
        far = np.flatnonzero((self._rejected_run == REINIT_FRAMES) & ~observed)
        if len(far):
            self._reinitialise(points, far)
        return self._emit()

    def _arriving_observations(self, information_m2, markers_world_m=None
                               ) -> tuple[np.ndarray, np.ndarray]:
        """`step`'s ``information_m2`` checked -> the whitening and the arrival test's
        covariance (M, 3, 3) each (`solver.marker_noise.observation_whitening`), NaN rows
        for the points."""
        m = len(self.marker_joints)
        whitening, covariance = np.full((2, m, 3, 3), np.nan)
        if information_m2 is None:
            return whitening, covariance
        info = np.asarray(information_m2, dtype=float)
        if info.shape != (m, 3, 3):
            raise ValueError(f"information_m2 must be ({m}, 3, 3), got {info.shape}")
        given = ~np.isnan(info).all(axis=(1, 2))
        if np.isnan(info[given]).any():
            raise ValueError("an observation's information is all numbers or all NaN")
        if np.isnan(markers_world_m[given]).any():
            raise ValueError("an observed marker needs a point of its observation")
        if given.any():
            whitening[given], covariance[given] = observation_whitening(info[given])
        return whitening, covariance

    def _only_frame(self, markers_world_m: np.ndarray) -> None:
        """The markers (M, 3) as the only frame's, all taken in: a take's first."""
        self.inlier_probability = np.ones((1, len(self.marker_joints)))
        self.targets = markers_world_m[None]
        self.target_whitening = self._arriving[0][None]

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
        self.target_whitening = np.zeros((0, len(self.marker_joints), 3, 3))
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
        self.target_whitening = self.target_whitening[1:]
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
            forward = Forward.of(self.layout, v, v[:, FRAME_POS], v[:, FRAME_HEADING], y)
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
        return Forward.of(self.layout, None, pose.root_pos_world_m, pose.heading_rad,
                           pose.y).frame(0)
















