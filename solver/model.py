"""The statistical dynamic model (paper §3–4, §5.2): PCA, m-order linear dynamics, a control
basis and Gaussian-mixture priors, learned from pose feature sequences.

    y_n = C x_n + D                                  (Eq. 1)   PCA of the pose features
    x_n - mu = sum_i A_i (x_{n-i} - mu) + B u_n      (Eq. 4)   dynamics about the clip mean mu
    p(u_n) = GMM,  p(x_n) = GMM                      (Eq. 13-14)

The dynamics are fitted on *per-clip-centred* states (each clip's mean state ``mu`` removed):
the prior then describes how a motion moves about its own mean, and a solver anchors ``mu``
(for example at the mean of the user's key frames) instead of being pulled to the training
subjects' average pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from solver.calibration import (Calibration, calibrate, clip_innovations,
                                innovation_prior_from_controls, root_acceleration_sigma,
                                take_style_covariance, tempered, uncalibrated)
from solver.gmm import GaussianMixture, fit_gaussian_mixture, supported_components
from solver.point_layout import PointLayout
from solver.pose import PoseLayout

#: PCA keeps the fewest components whose variance reaches this fraction of the total.
DEFAULT_VARIANCE_KEPT = 0.9995
#: The control basis keeps the fewest singular vectors of Z whose energy (sum of squared
#: singular values) reaches this fraction of the total.
DEFAULT_CONTROL_ENERGY = 0.80
DEFAULT_ORDER = 3
#: Strength of the dynamics fit's pull towards its target, in frames (`fit_transition`), where
#: none is given and none can be chosen (one training subject; `pantomap crossval`); `pantomap
#: train` otherwise chooses it by leave-subject-out cross-validation (`solver.calibration`).
DEFAULT_RIDGE = 300.0
#: What the dynamics fit is pulled towards (`ridge_target`): motion that keeps its velocity,
#: or a random walk (motion that keeps its pose, whose in-betweens are linear interpolation).
RIDGE_TARGETS = ("constant-velocity", "random-walk")
DEFAULT_COMPONENTS = 4
#: What `train_model` reports to its progress callback, in order.
TRAINING_STAGES = ("calibration (leave-subject-out)", "PCA and dynamics", "control prior (EM)",
                   "initial-state prior (EM)", "innovation prior (EM)")


#: Bounds of the training options: a model's rate, its dynamic order (frames of history),
#: its PCA and control dimensions and its mixtures' components. Far beyond any use (the
#: paper's order is 3 and its dx some 30); an order or a mixture that size would take the
#: memory of the machine.
MAX_MODEL_FPS = 1000.0
MAX_ORDER = 100
MAX_DIMENSIONS = 1000
MAX_COMPONENTS = 100


@dataclass(frozen=True)
class TrainingSettings:
    """Validated once at the command line.

    order : m, the number of past frames the dynamics see (>= 1)
    num_controls : du, or None to choose it by ``control_energy``
    num_states : dx, or None to choose it by ``variance_kept``
    num_components : K, Gaussians in each mixture prior
    ridge : the dynamics fit's ridge (frames), or None to choose it by cross-validation
    max_spectral_radius : the fitted transition is scaled to at most this spectral radius
        (`stabilised_transition`) before its residuals are taken, so the densities are
        calibrated for the dynamics the solvers run; None: as fitted
    """

    fps: float = 30.0
    order: int = DEFAULT_ORDER
    num_controls: int | None = None
    num_states: int | None = None
    num_components: int = DEFAULT_COMPONENTS
    variance_kept: float = DEFAULT_VARIANCE_KEPT
    control_energy: float = DEFAULT_CONTROL_ENERGY
    ridge: float | None = None
    ridge_target: str = RIDGE_TARGETS[0]
    max_spectral_radius: float | None = None
    seed: int = 0

    def __post_init__(self):
        if not (0 < self.fps <= MAX_MODEL_FPS):
            raise ValueError(f"--fps must be a frame rate in (0, {MAX_MODEL_FPS:g}], got "
                             f"{self.fps:g}")
        if not 1 <= self.order <= MAX_ORDER:
            raise ValueError(f"--order must be from 1 to {MAX_ORDER}, got {self.order}")
        if self.num_controls is not None and not 0 <= self.num_controls <= MAX_DIMENSIONS:
            raise ValueError(f"--controls must be from 0 to {MAX_DIMENSIONS}, got "
                             f"{self.num_controls}")
        if self.num_states is not None and not 1 <= self.num_states <= MAX_DIMENSIONS:
            raise ValueError(f"--states must be from 1 to {MAX_DIMENSIONS}, got "
                             f"{self.num_states}")
        if not 1 <= self.num_components <= MAX_COMPONENTS:
            raise ValueError(f"--components must be from 1 to {MAX_COMPONENTS}, got "
                             f"{self.num_components}")
        if self.ridge is not None and not 0 <= self.ridge < float("inf"):
            raise ValueError(f"--ridge must be a number >= 0, got {self.ridge}")
        if self.ridge_target not in RIDGE_TARGETS:
            raise ValueError(f"--ridge-target must be one of {', '.join(RIDGE_TARGETS)}, got "
                             f"{self.ridge_target!r}")
        if not (0 < self.variance_kept <= 1 and 0 < self.control_energy <= 1):
            raise ValueError("variance and energy fractions must lie in (0, 1]")


@dataclass(frozen=True, eq=False)
class Pca:
    """basis C (dy, dx) with orthonormal columns, mean D (dy,), and the variance of every
    principal direction (dy,) for reporting and for choosing dx."""

    basis: np.ndarray
    mean: np.ndarray
    variances: np.ndarray

    def states_from_features(self, y: np.ndarray) -> np.ndarray:
        return (np.asarray(y) - self.mean) @ self.basis

    def features_from_states(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x) @ self.basis.T + self.mean


@dataclass(frozen=True, eq=False)
class LinearDynamics:
    """transition (m, dx, dx) with ``transition[i-1] = A_i``; control_basis B (dx, du),
    orthonormal columns; control_singular_values (dx,) of the residual matrix Z (Eq. 8);
    residual_variance_perp: the per-dimension variance of the residual left outside B's span
    (sigma_perp^2, for a solver that integrates u out). ``perpendicular_basis`` (dx, dx-du),
    an orthonormal basis of the complement of B's span, is derived once."""

    transition: np.ndarray
    control_basis: np.ndarray
    control_singular_values: np.ndarray
    residual_variance_perp: float

    def __post_init__(self):
        dx, du = np.shape(self.control_basis)
        if du == 0:
            perp = np.eye(dx)
        else:
            q, _ = np.linalg.qr(np.concatenate([self.control_basis, np.eye(dx)], axis=1))
            perp = q[:, du:dx]
        object.__setattr__(self, "perpendicular_basis", perp)

    @property
    def order(self) -> int:
        return self.transition.shape[0]


@dataclass(frozen=True, eq=False)
class StatisticalModel:
    """Everything `pantomap train` learns; `solver.model_file` stores it.

    layout : what a feature vector y stands for: a skeleton's pose (`PoseLayout`) or the
        positions of a set of points such as face markers (`PointLayout`); everything else
        is the same for both."""

    layout: PoseLayout | PointLayout
    fps: float
    pca: Pca
    dynamics: LinearDynamics
    control_prior: GaussianMixture
    initial_state_prior: GaussianMixture
    training: dict = field(default_factory=dict)
    #: the calibrated densities the solvers use (`solver.calibration`); a model stored before
    #: calibration existed gets the paper's innovation density at temperature 1
    calibration: Calibration | None = None

    def __post_init__(self):
        if self.calibration is None:
            dyn = self.dynamics
            object.__setattr__(self, "calibration", uncalibrated(
                innovation_prior_from_controls(self.control_prior, dyn.control_basis,
                                               dyn.residual_variance_perp),
                self.initial_state_prior, self.training.get("settings", {}).get("ridge", 0.0),
                None, "stored without calibration"))

    @property
    def num_states(self) -> int:
        return self.pca.basis.shape[1]

    @property
    def num_controls(self) -> int:
        return self.dynamics.control_basis.shape[1]


def fit_pca(features: np.ndarray, num_states: int | None, variance_kept: float) -> Pca:
    """PCA of stacked feature vectors (N, dy); dx = num_states, or the fewest components
    whose variance reaches ``variance_kept`` of the total."""
    mean = features.mean(axis=0)
    _, s, vt = np.linalg.svd(features - mean, full_matrices=False)
    variances = s * s / max(len(features) - 1, 1)
    if num_states is None:
        share = np.cumsum(variances) / np.sum(variances)
        num_states = int(np.searchsorted(share, variance_kept - 1e-12) + 1)
    num_states = min(num_states, len(variances))
    return Pca(vt[:num_states].T.copy(), mean, variances)


def lagged(states: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Regression rows of one clip: targets x_n (N-m, dx) and [x_{n-1} .. x_{n-m}]
    (N-m, m*dx)."""
    n = len(states)
    past = np.concatenate([states[order - i:n - i] for i in range(1, order + 1)], axis=1)
    return states[order:], past


def ridge_target_transition(target: str, order: int, dim: int) -> np.ndarray:
    """The transition (m, dx, dx) a dynamics fit is pulled towards (`RIDGE_TARGETS`)."""
    if target == "random-walk":
        transition = np.zeros((order, dim, dim))
        transition[0] = np.eye(dim)
        return transition
    return smooth_motion_transition(order, dim)


def smooth_motion_transition(order: int, dim: int) -> np.ndarray:
    """The dynamics of motion that keeps its velocity, ``x_n = 2 x_{n-1} - x_{n-2}`` (for
    m = 1: ``x_n = x_{n-1}``), as (m, dx, dx): what the fit shrinks towards."""
    transition = np.zeros((order, dim, dim))
    if order == 1:
        transition[0] = np.eye(dim)
    else:
        transition[0] = 2.0 * np.eye(dim)
        transition[1] = -np.eye(dim)
    return transition


def companion_matrix(transition: np.ndarray) -> np.ndarray:
    """The (m dx, m dx) first-order form of ``x_n = sum_i A_i x_{n-i}`` on the stacked state
    ``[x_n, ..., x_{n-m+1}]``."""
    m, dx, _ = transition.shape
    out = np.zeros((m * dx, m * dx))
    out[:dx] = np.concatenate(list(transition), axis=1)
    out[dx:, :-dx] = np.eye((m - 1) * dx)
    return out


def spectral_radius(transition: np.ndarray) -> float:
    """Largest eigenvalue modulus of the dynamics (> 1: some mode grows without bound)."""
    return float(np.abs(np.linalg.eigvals(companion_matrix(transition))).max())


def stabilised_transition(transition: np.ndarray, max_radius: float = 1.0) -> np.ndarray:
    """The transition with every eigenvalue scaled by ``s = max_radius / radius`` when the
    radius exceeds ``max_radius`` (``A_i -> s^i A_i`` turns each mode ``lambda`` into
    ``s lambda``); unchanged otherwise."""
    radius = spectral_radius(transition)
    if radius <= max_radius:
        return transition
    s = max_radius / radius
    return np.stack([a * s ** (i + 1) for i, a in enumerate(transition)])


def fit_transition(clip_states: list[np.ndarray], order: int, ridge: float = 0.0,
                   ridge_target: str = RIDGE_TARGETS[0]) -> tuple[np.ndarray, np.ndarray]:
    """A_1..A_m by least squares over all clips (Eq. 6), each clip centred on its own mean.

    ridge : strength of a Tikhonov prior pulling the fit towards the ``ridge_target`` transition
        (`ridge_target_transition`: constant velocity by default, or a random walk),
        counted in frames: the prior weighs as much as ``ridge`` typical frames of data (its
        weight is ``ridge`` times the normal matrix's mean diagonal per frame), so it matters
        on small training sets and fades on large ones. 0 is the paper's plain least squares.
        With few frames per unknown (m * dx per output) plain least squares overfits the
        training subjects; BENCHMARKS.md has the measured effect on held-out subjects.
    Returns transition (m, dx, dx) and the residuals Z (N, dx) (Eq. 7), stacked over clips.
    """
    rows = [lagged(x - x.mean(axis=0), order) for x in clip_states if len(x) > order]
    if not rows:
        raise ValueError(f"no clip is longer than the dynamic order {order}")
    target = np.concatenate([r[0] for r in rows])
    past = np.concatenate([r[1] for r in rows])
    dx = target.shape[1]
    if len(target) < past.shape[1] and ridge <= 0:
        raise ValueError(f"{len(target)} frames are too few to fit order-{order} dynamics in "
                         f"{dx} dimensions")
    if ridge > 0:
        normal = past.T @ past
        weight = ridge * np.trace(normal) / (len(normal) * len(target))
        prior = ridge_target_transition(ridge_target, order, dx).transpose(0, 2, 1).reshape(
            order * dx, dx)
        coef = np.linalg.solve(normal + weight * np.eye(len(normal)),
                               past.T @ target + weight * prior)
    else:
        coef, *_ = np.linalg.lstsq(past, target, rcond=None)             # (m*dx, dx)
    transition = coef.reshape(order, dx, dx).transpose(0, 2, 1).copy()
    return transition, target - past @ coef


def control_basis_from_residuals(residuals: np.ndarray, num_controls: int | None,
                                 control_energy: float) -> tuple[np.ndarray, np.ndarray]:
    """SVD ``Z = W S V^T`` (Eq. 8): B = W[:, :du]. Returns all of W (dx, dx) and S (dx,),
    and du, chosen by ``control_energy`` when num_controls is None."""
    w, s, _ = np.linalg.svd(residuals.T, full_matrices=False)
    if num_controls is None:
        share = np.cumsum(s * s) / np.sum(s * s)
        num_controls = int(np.searchsorted(share, control_energy - 1e-12) + 1)
    return w, s, min(num_controls, len(s))


def perpendicular_variance(residuals: np.ndarray, basis: np.ndarray) -> float:
    """Mean squared residual per dimension outside span(B)."""
    dx, du = basis.shape
    if du >= dx:
        return 0.0
    outside = residuals - (residuals @ basis) @ basis.T
    return float(np.sum(outside * outside) / (len(residuals) * (dx - du)))


def fit_linear_system(clip_features: list[np.ndarray], settings: TrainingSettings
                      ) -> tuple[Pca, np.ndarray, np.ndarray, np.ndarray, int, np.ndarray]:
    """The linear part of the model: PCA, transition, full control SVD (W, S) and du.

    Returns pca, transition, W, S, du and the residuals Z.
    """
    pca = fit_pca(np.concatenate(clip_features), settings.num_states, settings.variance_kept)
    clip_states = [pca.states_from_features(y) for y in clip_features]
    ridge = DEFAULT_RIDGE if settings.ridge is None else settings.ridge
    transition, residuals = fit_transition(clip_states, settings.order, ridge,
                                           settings.ridge_target)
    if settings.max_spectral_radius is not None:
        transition = stabilised_transition(transition, settings.max_spectral_radius)
        residuals = np.concatenate([clip_innovations(x, transition) for x in clip_states])
    w, s, du = control_basis_from_residuals(residuals, settings.num_controls,
                                            settings.control_energy)
    return pca, transition, w, s, du, residuals


def train_model(layout: PoseLayout | PointLayout, clip_features: list[np.ndarray],
                settings: TrainingSettings, training_info: dict | None = None, progress=None,
                clip_subjects: list[str] | None = None,
                clip_roots: list[np.ndarray] | None = None) -> StatisticalModel:
    """Learn the whole model from per-clip feature sequences (each (T_c, dy) at settings.fps).

    progress : optional callable(str) told as each of the `TRAINING_STAGES` ends.
    clip_subjects : each clip's subject, for the leave-subject-out calibration
        (`solver.calibration`); without them (or with one subject) the model is not calibrated:
        the settings' ridge, temperatures 1.
    clip_roots : each clip's root track (T_c, 4: world position m, heading rad), for the
        root acceleration scale (body models).
    """
    done = progress or (lambda _stage: None)
    report = calibrate(clip_features, clip_subjects or ["one"] * len(clip_features), settings,
                       fit_linear_system)
    settings = replace(settings, ridge=report["ridge"])
    learned_radius = spectral_radius(fit_linear_system(
        clip_features, replace(settings, max_spectral_radius=None))[1])
    done(TRAINING_STAGES[0])
    pca, transition, w, s, du, residuals = fit_linear_system(clip_features, settings)
    basis = w[:, :du].copy()
    dynamics = LinearDynamics(transition, basis, s, perpendicular_variance(residuals, basis))
    done(TRAINING_STAGES[1])
    clip_states = [pca.states_from_features(y) for y in clip_features]
    states = np.concatenate(clip_states)
    # too few frames for K full Gaussians: fewer, said in the training record
    k_control = supported_components(len(residuals), basis.shape[1], settings.num_components)
    k_initial = supported_components(len(states), states.shape[1], settings.num_components)
    k_state = supported_components(len(states), states.shape[1], report["state_components"])
    k_innovation = supported_components(len(residuals), residuals.shape[1],
                                        report["innovation_components"])
    control_prior = fit_gaussian_mixture(residuals @ basis, k_control, settings.seed)
    done(TRAINING_STAGES[2])
    initial_prior = fit_gaussian_mixture(states, k_initial, settings.seed)
    state_prior = (initial_prior if k_state == k_initial
                   else fit_gaussian_mixture(states, k_state, settings.seed))
    done(TRAINING_STAGES[3])
    innovation_prior = fit_gaussian_mixture(residuals, k_innovation, settings.seed)
    done(TRAINING_STAGES[4])
    root_sigma = None if clip_roots is None else root_acceleration_sigma(clip_roots)
    calibration = Calibration(
        tempered(innovation_prior, report["innovation_temperature"],
                 report["innovation_shrinkage"]),
        tempered(state_prior, report["state_temperature"], report["state_shrinkage"]),
        report["ridge"],
        report["innovation_temperature"], report["state_temperature"], root_sigma, report,
        take_style_covariance(clip_states))
    info = {**(training_info or {}), "learned_spectral_radius": learned_radius}
    if min(k_control, k_initial) < settings.num_components:
        info["fewer_components"] = (
            f"{len(states)} frames in {states.shape[1]} state dimensions support "
            f"{min(k_control, k_initial)} Gaussian(s) per mixture, not the "
            f"{settings.num_components} asked for: the priors have {k_control} (controls) and "
            f"{k_initial} (initial state)")
    if "settings" in info:
        info["settings"] = {**info["settings"], "ridge": report["ridge"]}
    return StatisticalModel(layout, settings.fps, pca, dynamics, control_prior, initial_prior,
                            info, calibration)
