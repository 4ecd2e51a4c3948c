"""The receding horizon's objective over its history and window frames, linearised, and its
damped Gauss-Newton solve: a part of `solver.horizon.RecedingHorizon` (`WindowEquations`).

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
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs

from solver.kinematics import forward_kinematics, points_world
from solver.marginal import Elimination, eliminated
from solver.objective import FRAME_HEADING, FRAME_POS, mixture_whitening
from solver.pose import NUM_GLOBAL, local_rotations, local_translations, pose_point_jacobian

#: When the observed markers lie this far (median, metres) from the warm start, the body is
#: lost (a performer re-entering, a recording looping back): the horizon starts afresh.
RESET_DISTANCE_M = 0.5
#: An iteration that lowers the objective (-2 log posterior, so a chi-square) by less than
#: this ends the solve: a posterior density ratio of exp(5e-4), far below what any data or
#: test could tell apart. Start frames converge in 3-5 iterations by it, not their 8 or 15.
CONVERGED_DECREASE = 1e-3
#: Levenberg-Marquardt damping: initial value (relative to the normal matrix's diagonal), and
#: the factor it grows by when a step does not lower the objective.
INITIAL_DAMPING = 1e-4
DAMPING_GROWTH = 10.0
MAX_DAMPING_TRIALS = 4


@dataclass(frozen=True, eq=False)
class Linearisation:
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
class Forward:
    """Window variables (F, n) and their forward kinematics: local and world joint
    transforms (F, J, ...)."""

    variables: np.ndarray
    rot_local: np.ndarray
    pos_local_m: np.ndarray
    rot_world: np.ndarray
    pos_world_m: np.ndarray

    @classmethod
    def of(cls, layout, variables, root_pos_world_m, heading_rad, y) -> "Forward":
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


class WindowEquations:
    """`RecedingHorizon`'s terms, their normal equations and the window's solve (module
    docstring); the state they read is `RecedingHorizon`'s."""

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
                "targets": np.nan_to_num(targets),
                "shapes": self._marker_shapes(self.target_whitening[:count])}

    def _marker_shapes(self, whitening: np.ndarray) -> np.ndarray | None:
        """(F, M, 3, 3) each marker residual's shape, by which its weighted residual is
        multiplied: the identity for a point (its weight holds its noise), and for a marker
        observed otherwise (`RecedingHorizon.step`'s ``information_m2``) its whitening times
        the noise scale its weight divides by, so that the two together are its whitening.
        None when every marker is a point (the shapes are all the identity)."""
        point = np.isnan(whitening[..., 0, 0])
        if point.all():
            return None
        scaled = self.marker_sigma_m[None, :, None, None] * np.nan_to_num(whitening)
        return np.where(point[..., None, None], np.eye(3), scaled)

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
        forward = Forward.of(self.layout, v, v[:, FRAME_POS], v[:, FRAME_HEADING], y)
        points = points_world(forward.rot_world, forward.pos_world_m, self.marker_joints,
                              self.marker_offsets_m)
        if keep:
            self._last_forward, self._last_points = forward, points
        return points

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
        shaped = points - terms["targets"]
        if terms["shapes"] is not None:
            shaped = np.einsum("fmij,fmj->fmi", terms["shapes"][:len(points)], shaped)
        return np.where(terms["seen"][..., None], root_w * shaped, 0.0).reshape(len(points),
                                                                                 -1)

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
                   eliminate_at: float | None = None) -> "Linearisation":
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
        lin = Linearisation(u, h, priors, points, jac_v, res, normal, gradient)
        if eliminate_at is None:
            return lin
        return replace(lin, elimination=(eliminate_at, self._eliminated(lin, eliminate_at)))

    @staticmethod
    def _eliminated(lin: "Linearisation", damping: float) -> Elimination:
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

    def _normal_equations(self, lin: "Linearisation", terms: dict
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residuals r, Gauss-Newton matrix J^T J ((H + F) n, (H + F) n) and gradient J^T r of
        the history and window frames: the markers' per-frame blocks, with this iteration's
        weights, added to the priors' part prepared in ``lin``."""
        r_m, jac_w, marker_gradient = self._marker_equations(lin, terms)
        gradient = lin.prior_gradient.copy()
        gradient[lin.num_history * lin.v.shape[1]:] += marker_gradient
        normal = with_marker_blocks(lin.prior_normal, jac_w, lin.num_history)
        return np.concatenate([r_m.ravel(), lin.prior_res]), normal, gradient

    def _marker_equations(self, lin: "Linearisation", terms: dict
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The markers' weighted residuals (F, 3 M), weighted Jacobian (F, 3 M, n) and
        gradient (F n,) in the window frames' variables."""
        r_m = self._marker_residuals(lin.points, terms)
        jac_w = self._weighted_jacobian(lin, terms["marker_weights"], terms["shapes"])
        return r_m, jac_w, np.einsum("kra,kr->ka", jac_w, r_m).ravel()

    @staticmethod
    def _weighted_jacobian(lin: "Linearisation", weights: np.ndarray,
                           shapes: np.ndarray | None) -> np.ndarray:
        """The markers' Jacobian (F', 3 M, n) of the window's first F' frames, each marker's
        rows times its shape (F', M, 3, 3; `_marker_shapes`, None: the identity) and the
        square root of its weight (F', M)."""
        n = lin.v.shape[1]
        if not len(weights):
            return np.zeros((0, 0, n))
        shaped = lin.jac_v[:len(weights)]
        if shapes is not None:
            shaped = np.einsum("fmij,fmjn->fmin", shapes[:len(weights)], shaped)
        return (shaped * np.sqrt(weights)[..., None, None]).reshape(len(weights), -1, n)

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

    def _solve(self, lin: "Linearisation", iterations: int, check_lost: bool = False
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
                seen = ~np.isnan(err) & np.isnan(self.target_whitening[-1, :, 0, 0])
                if seen.any() and median_of_few(err[seen]) > RESET_DISTANCE_M:
                    return None
            terms = {**lin.priors, **self._marker_weights()}
            r_m, jac_w, marker_gradient = self._marker_equations(lin, terms)
            cost = float(r_m.ravel() @ r_m.ravel() + lin.prior_res @ lin.prior_res)
            window = slice(lin.num_history * v.shape[1], None)
            diagonal = np.maximum(np.diag(lin.prior_normal)[window]
                                  + np.sum(jac_w * jac_w, axis=1).ravel(), 1e-9)
            for _ in range(MAX_DAMPING_TRIALS):
                elimination = self._eliminated(lin, damping)
                lhs = with_marker_blocks(elimination.normal, jac_w, 0)
                lhs[np.diag_indices_from(lhs)] += damping * diagonal
                step = -solve_positive_definite(lhs, elimination.gradient + marker_gradient)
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


def with_marker_blocks(normal: np.ndarray, jac_w: np.ndarray, first: int) -> np.ndarray:
    """A copy of the Gauss-Newton matrix ``normal`` with each frame's weighted marker
    Jacobian (F', 3 M, n) added as its block, frames from ``first`` on."""
    out = normal.copy()
    n = jac_w.shape[-1]
    for k, block in enumerate(jac_w, start=first):
        out[k * n:(k + 1) * n, k * n:(k + 1) * n] += block.T @ block
    return out


def median_of_few(values: np.ndarray) -> float:
    """The median of a few values (1-D, no NaN), without `numpy.median`'s per-call cost."""
    ordered = np.sort(values)
    return 0.5 * float(ordered[(len(ordered) - 1) // 2] + ordered[len(ordered) // 2])


def solve_positive_definite(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``matrix^-1 rhs`` for a symmetric positive-definite matrix, by LAPACK's Cholesky
    (potrf/potrs) without scipy's wrappers' per-call checks; LinAlgError if it is not
    positive definite."""
    factor, info = dpotrf(matrix, lower=False, clean=False)
    if info != 0:
        raise np.linalg.LinAlgError(f"the Levenberg-Marquardt system is not positive definite "
                                    f"(potrf info {info})")
    solution, info = dpotrs(factor, rhs, lower=False)
    return solution
