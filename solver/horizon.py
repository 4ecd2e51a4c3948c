"""The receding horizon (DESIGN §3): the offline objective over a short sliding window.

Each new marker frame is appended to a window of at most ``window`` frames; the frames that
fall out of the window are committed and become fixed history for the dynamics term (they
replace the initial-state prior). The new frame is warm-started by extrapolating the learned
dynamics (states) and constant velocity (root position and heading); then a bounded number of
damped Gauss-Newton (Levenberg-Marquardt) iterations of `solver.synthesis.minimise` run on the
same residuals and Jacobians as `pantomap solve`, and a pose is emitted: the newest frame
(``lag = 0``), or frame ``t - lag``, optionally extrapolated ``predict`` frames ahead.

This is the reference implementation: correct, not yet fast (issue 4's per-frame budget needs
a leaner path, to be checked against this one).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from solver.constraints import DEFAULT_WEIGHTS, ConstraintSet, PointPosition
from solver.model import StatisticalModel
from solver.objective import FRAME_HEADING, FRAME_POS, PriorWeights, SynthesisSetup, \
    frame_states
from solver.pose import NUM_GLOBAL, PoseFeatures
from solver.skeleton import Skeleton
from solver.synthesis import SolverSettings, heading_from_points, minimise, output_layout


@dataclass(frozen=True)
class HorizonSettings:
    """window : frames in the optimisation window (default about 1 s at 30 fps)
    iterations : Gauss-Newton iterations per new frame
    lag : emit frame t - lag (0: the newest)
    predict : extrapolate the emitted pose this many frames ahead with the dynamics
    marker_weight : weight of each marker's position residual (robust loss)
    """

    window: int = 30
    iterations: int = 3
    lag: int = 0
    predict: int = 0
    marker_weight: float = DEFAULT_WEIGHTS["position"]
    prior: PriorWeights = field(default_factory=lambda: PriorWeights(root_velocity=0.0))

    def __post_init__(self):
        if self.window < 2 or self.iterations < 1 or self.lag < 0 or self.predict < 0:
            raise ValueError("window must be >= 2, iterations >= 1, lag and predict >= 0")
        if self.lag >= self.window:
            raise ValueError(f"lag {self.lag} must be smaller than the window {self.window}")


class RecedingHorizon:
    """The live solver's state: the window's variables and the committed history."""

    def __init__(self, model: StatisticalModel, skeleton: Skeleton, marker_joints: np.ndarray,
                 marker_offsets_m: np.ndarray, fps: float, settings: HorizonSettings):
        self.model, self.settings, self.fps = model, settings, float(fps)
        self.layout = output_layout(model, skeleton)
        self.marker_joints = np.asarray(marker_joints, dtype=np.int64)
        self.marker_offsets_m = np.asarray(marker_offsets_m, dtype=float)
        n = NUM_GLOBAL + model.num_states
        self.variables = np.zeros((0, n))
        self.targets = np.zeros((0, len(self.marker_joints), 3))
        self.history: np.ndarray | None = None          # (m, n) committed frames

    @property
    def _states(self):
        return frame_states(self.model.num_states)

    def _warm_start(self, markers_world_m: np.ndarray) -> np.ndarray:
        """The new frame's initial variables."""
        known = self.variables if self.history is None else np.concatenate(
            [self.history, self.variables])
        if len(known) == 0:
            return self._first_frame(markers_world_m)
        v = known[-1].copy()
        if len(known) >= 2:
            v[:NUM_GLOBAL] = 2 * known[-1, :NUM_GLOBAL] - known[-2, :NUM_GLOBAL]
        if len(known) >= self.model.dynamics.order:
            v[self._states] = self._extrapolate(known[:, self._states], 1)
        return v

    def _extrapolate(self, states: np.ndarray, steps: int) -> np.ndarray:
        """The state ``steps`` frames after the last of ``states`` (T >= m, dx) under the
        dynamics without controls, about the states' mean."""
        transition = self.model.dynamics.transition
        m = len(transition)
        mu = states.mean(axis=0)
        x = list(states[-m:] - mu)
        for _ in range(steps):
            x.append(sum(transition[i - 1] @ x[-i] for i in range(1, m + 1)))
        return mu + x[-1]

    def _first_frame(self, markers_world_m: np.ndarray) -> np.ndarray:
        """The mean pose, at the markers' centre (or the body root's marker), facing them."""
        v = np.zeros(NUM_GLOBAL + self.model.num_states)
        seen = ~np.any(np.isnan(markers_world_m), axis=1)
        root = self.layout.body_root
        on_root = seen & (self.marker_joints == root) & ~np.any(self.marker_offsets_m, axis=1)
        if on_root.any():
            v[FRAME_POS] = markers_world_m[on_root][0]
        elif seen.any():
            v[FRAME_POS] = markers_world_m[seen].mean(axis=0)
        cs = ConstraintSet(1, self.fps, positions=self._positions(markers_world_m[None]))
        v[FRAME_HEADING] = heading_from_points(self.layout, self.model, cs,
                                               v[None, FRAME_POS])[0]
        return v

    def _positions(self, targets: np.ndarray) -> tuple[PointPosition, ...]:
        frames = np.arange(len(targets))
        return tuple(PointPosition(int(j), off, frames, targets[:, i],
                                   self.settings.marker_weight, robust=True)
                     for i, (j, off) in enumerate(zip(self.marker_joints, self.marker_offsets_m)))

    def step(self, markers_world_m: np.ndarray) -> PoseFeatures:
        """Take one frame of marker positions (M, 3), NaN = not seen; return the emitted pose
        (root position, heading and features of one frame, arrays of shape (1, ...))."""
        markers_world_m = np.asarray(markers_world_m, dtype=float)
        new = self._warm_start(markers_world_m)
        self.variables = np.concatenate([self.variables, new[None]])
        self.targets = np.concatenate([self.targets, markers_world_m[None]])
        if len(self.variables) > self.settings.window:
            committed = self.variables[:1]
            self.history = committed if self.history is None else np.concatenate(
                [self.history, committed])[-self.model.dynamics.order:]
            self.variables, self.targets = self.variables[1:], self.targets[1:]
        self.variables = self._solve()
        return self._emit()

    def _setup(self) -> SynthesisSetup:
        k = len(self.variables)
        cs = ConstraintSet(k, self.fps, positions=self._positions(self.targets))
        m = self.model.dynamics.order
        history = None
        if self.history is not None and len(self.history) >= m:
            history = self.history[-m:, self._states]
        states = self.variables[:, self._states] if history is None else np.concatenate(
            [history, self.variables[:, self._states]])
        return SynthesisSetup(self.model, self.layout, cs, states.mean(axis=0), history,
                              np.zeros((k, self.layout.num_features)),
                              np.zeros((max(k - 1, 0), NUM_GLOBAL)), self.settings.prior)

    def _solve(self) -> np.ndarray:
        settings = SolverSettings(max_iterations=self.settings.iterations,
                                  prior=self.settings.prior, tolerance=0.0)
        v, _, _, _ = minimise(self._setup(), self.variables, settings)
        return v

    def _emit(self) -> PoseFeatures:
        s = self.settings
        v = self.variables
        at = max(len(v) - 1 - s.lag, 0)
        out = v[at].copy()
        if s.predict:
            velocity = v[at, :NUM_GLOBAL] - v[max(at - 1, 0), :NUM_GLOBAL]
            out[:NUM_GLOBAL] += s.predict * velocity
            if at + 1 >= self.model.dynamics.order:
                out[self._states] = self._extrapolate(v[:at + 1, self._states], s.predict)
        y = self.model.pca.features_from_states(out[None, self._states])
        return PoseFeatures(out[None, FRAME_POS], out[None, FRAME_HEADING], y)
