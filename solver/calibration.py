"""The calibrated densities of a model (issue 17; BENCHMARKS.md, "The calibrated
objective"): chosen by leave-subject-out cross-validation, so that the prior is as confident as
a performer it never saw shows it may be, not as confident as its own training frames.

A model fitted to a few subjects explains their frames far better than a new performer's; a
density whose covariances come from the training residuals alone is over-confident, and MAP
then trusts it over the data. Here every density keeps its learned shape, and its scale is
what held-out subjects show:

innovation density
    a Gaussian mixture over the whole innovation ``z_t = (x_t - mu) - sum_i A_i (x_{t-i} -
    mu)`` (dx), fitted by EM on the training residuals Z (Eq. 7), its covariances shrunk
    towards their mean variance (``innovation_shrinkage``) and multiplied by
    ``innovation_temperature`` (`tempered`). It replaces the split into a control mixture
    inside span(B) and a fixed stiffness 1/sigma_perp^2 outside it.
state density
    the state mixture p(x) (Eq. 14), shrunk and tempered the same way (``state_shrinkage``,
    ``state_temperature``).
dynamics ridge
    the strength of the transition fit's pull to constant velocity (`fit_transition`), in
    frames.

Procedure (`calibrate`): for every training subject s in turn, fit PCA and dynamics on the
other subjects (each ridge of `RIDGE_GRID`, or only the settings' ridge when it is given), and
score subject s's states and innovations in that fold's subspace. The ridge is the one whose
held-out innovations are most likely under a Gaussian fitted to the fold's training residuals
at its best common temperature (a closed form). At that ridge, each fold's mixtures of 1 and
of the settings' K components score the held-out samples at every shrinkage of
`SHRINKAGE_GRID` and temperature of `TEMPERATURE_GRID`; each density takes the component
count, shrinkage and temperature with the highest summed held-out log-likelihood (a single
Gaussian, when the mixture's extra components describe only the training subjects). With fewer than
two subjects nothing can be held out: the ridge is the settings' (or `DEFAULT_RIDGE`), K components,
both temperatures 1, and the report says so.

Root acceleration (body models): the root's world position (m) and heading (rad) have no
learned dynamics; their second differences per frame in the training clips give a Gaussian
scale per coordinate (`root_acceleration_sigma`, m/frame^2 and rad/frame^2).

Style (`take_style_covariance`): a performer, or a take, holds its own mean pose for the whole
take, which the per-frame densities treat as independent draws. The covariance of the
training clips' mean states (frame-weighted, PCA units) is how far a take's mean strays from
the training mean. The solvers do not move their estimate by it (an estimate of it from the
take's own frames only confirms the solver's errors: BENCHMARKS.md, issue 17, session 11); the
posterior uncertainty adds the bias it leaves in the estimate (`solver.posterior`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from solver.gmm import GaussianMixture, fit_gaussian_mixture

#: Dynamics ridges tried (frames; `fit_transition`).
RIDGE_GRID = (0.0, 30.0, 100.0, 300.0, 1000.0, 3000.0)
#: Covariance temperatures tried, log-spaced from 0.5 to 1000.
TEMPERATURE_GRID = tuple(float(t) for t in np.geomspace(0.5, 1000.0, 34))
#: Shrinkages tried: each covariance is pulled towards its mean variance times the identity,
#: ``(1 - s) Sigma + s (tr Sigma / d) I``, so that a direction the training subjects hardly
#: moved in is not a near-infinite stiffness for a performer who moves in it.
SHRINKAGE_GRID = (0.0, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0)


@dataclass(frozen=True, eq=False)
class Calibration:
    """The densities the solvers use, calibrated.

    innovation_prior : mixture over z (dx), already shrunk and tempered (`tempered`)
    state_prior : mixture over x (dx), already shrunk and tempered
    root_acceleration_sigma : (4,) per-frame second-difference scale of the root's world
        position (m/frame^2, x y z) and heading (rad/frame^2), or None (point models)
    report : how they were chosen (JSON-able): ridge, temperatures, folds, held-out scores
    style_covariance : module docstring
    """

    innovation_prior: GaussianMixture
    state_prior: GaussianMixture
    ridge: float
    innovation_temperature: float
    state_temperature: float
    root_acceleration_sigma: np.ndarray | None
    report: dict = field(default_factory=dict)
    #: (dx, dx) the covariance of a take's mean state about the training mean
    #: (`take_style_covariance`), or None (a model stored before it was learned)
    style_covariance: np.ndarray | None = None


def tempered(gmm: GaussianMixture, temperature: float, shrinkage: float = 0.0
             ) -> GaussianMixture:
    """The mixture with every covariance shrunk by ``shrinkage`` (`SHRINKAGE_GRID`) and
    multiplied by ``temperature``."""
    d = gmm.dim
    level = np.trace(gmm.covariances, axis1=1, axis2=2) / max(d, 1)
    covs = (1.0 - shrinkage) * gmm.covariances + shrinkage * level[:, None, None] * np.eye(d)
    return GaussianMixture(gmm.weights, gmm.means, temperature * covs)


def clip_innovations(states: np.ndarray, transition: np.ndarray) -> np.ndarray:
    """Innovations (T - m, dx) of one clip's states (T, dx) about its own mean, as the
    dynamics are fitted (`solver.model.fit_transition`)."""
    m = len(transition)
    x = states - states.mean(axis=0)
    if len(x) <= m:
        return np.zeros((0, x.shape[1]))
    z = x[m:].copy()
    for i in range(1, m + 1):
        z -= x[m - i:len(x) - i] @ transition[i - 1].T
    return z


def gaussian_held_out_score(train_residuals: np.ndarray, held_out: np.ndarray
                            ) -> tuple[float, float, int]:
    """For a zero-mean Gaussian with the training residuals' covariance S: the held-out
    samples' summed squared Mahalanobis distance, ``log det S`` times their count, and their
    count times the dimension: what the best common temperature of several folds needs
    (`best_gaussian_score`)."""
    d = train_residuals.shape[1]
    cov = train_residuals.T @ train_residuals / max(len(train_residuals), 1)
    cov += 1e-12 * np.eye(d) * max(np.trace(cov) / d, 1e-12)
    chol = np.linalg.cholesky(cov)
    white = np.linalg.solve(chol, held_out.T)
    logdet = 2.0 * float(np.sum(np.log(np.diag(chol))))
    return float(np.sum(white * white)), logdet * len(held_out), len(held_out) * d


def best_gaussian_score(scores: list[tuple[float, float, int]]) -> tuple[float, float]:
    """The held-out log-likelihood per sample dimension at the best common temperature of
    the folds' `gaussian_held_out_score`s, and that temperature (closed form: the mean
    Mahalanobis distance per dimension)."""
    maha = sum(s[0] for s in scores)
    logdet = sum(s[1] for s in scores)
    nd = sum(s[2] for s in scores)
    temperature = maha / nd
    ll = -0.5 * (maha / temperature + logdet + nd * np.log(2 * np.pi * temperature))
    return ll / nd, temperature


def mixture_scores(gmm: GaussianMixture, samples: np.ndarray,
                   temperatures=TEMPERATURE_GRID, shrinkages=SHRINKAGE_GRID) -> np.ndarray:
    """(S, T) summed log-density of samples (N, d) under the mixture at each shrinkage and
    temperature (`tempered`), from one eigendecomposition per component: shrinking and
    tempering keep each covariance's eigenvectors."""
    samples = np.asarray(samples, dtype=float)
    n, d = samples.shape
    temps = np.asarray(temperatures, float)
    out = np.empty((len(shrinkages), len(temps)))
    parts = []
    for k in range(gmm.num_components):
        e, u = np.linalg.eigh(gmm.covariances[k])
        w2 = ((samples - gmm.means[k]) @ u) ** 2                         # (N, d)
        parts.append((np.log(gmm.weights[k]), np.maximum(e, 0.0), e.mean(), w2))
    for a, s in enumerate(shrinkages):
        comp = []
        for log_w, e, level, w2 in parts:
            ev = (1.0 - s) * e + s * level
            if np.any(ev <= 0):
                comp.append(np.full((n, len(temps)), -np.inf))
                continue
            maha = w2 @ (1.0 / ev)                                       # (N,)
            logdet = float(np.sum(np.log(ev)))
            comp.append(log_w - 0.5 * (maha[:, None] / temps + logdet + d * np.log(temps)
                                       + d * np.log(2 * np.pi)))
        comp = np.stack(comp)                                            # (K, N, T)
        top = np.max(comp, axis=0)
        out[a] = np.sum(top + np.log(np.sum(np.exp(comp - top), axis=0)), axis=0)
    return out


def root_acceleration_sigma(clip_roots: list[np.ndarray]) -> np.ndarray:
    """(4,) RMS of the per-frame second differences of the clips' root tracks (T, 4):
    world position (m) and unwrapped heading (rad)."""
    acc = np.concatenate([r[2:] - 2 * r[1:-1] + r[:-2] for r in clip_roots if len(r) >= 3])
    return np.sqrt(np.mean(acc * acc, axis=0))


def take_style_covariance(clip_states: list[np.ndarray]) -> np.ndarray:
    """(dx, dx) the frame-weighted covariance of the clips' mean states (each clip (T_c, dx))
    about their frame-weighted mean: the spread of a take's own mean pose (module docstring).
    Zero with one clip (no spread to measure)."""
    frames = np.array([len(x) for x in clip_states], dtype=float)
    means = np.array([x.mean(axis=0) for x in clip_states])
    centred = means - np.average(means, axis=0, weights=frames)
    return np.einsum("c,ca,cb->ab", frames, centred, centred) / frames.sum()


def innovation_prior_from_controls(control_prior: GaussianMixture, basis: np.ndarray,
                                   variance_perp: float) -> GaussianMixture:
    """The innovation density the paper's model implies, ``z = B u + e``, u ~ control mixture,
    e ~ N(0, sigma_perp^2 I) outside span(B): means B phi_k, covariances B Lambda_k B^T +
    sigma_perp^2 (I - B B^T) (for models stored before calibration existed)."""
    dx, du = basis.shape
    perp = max(variance_perp, 1e-12) * (np.eye(dx) - basis @ basis.T)
    means = control_prior.means @ basis.T if du else np.zeros((1, dx))
    covs = (basis @ control_prior.covariances @ basis.T if du else np.zeros((1, dx, dx))) + perp
    weights = control_prior.weights if du else np.ones(1)
    return GaussianMixture(weights, means, covs)


def uncalibrated(innovation_prior: GaussianMixture, state_prior: GaussianMixture,
                 ridge: float, root_sigma: np.ndarray | None, why: str) -> Calibration:
    return Calibration(innovation_prior, state_prior, float(ridge), 1.0, 1.0, root_sigma,
                       {"calibrated": False, "why": why})


def calibrate(clip_features: list[np.ndarray], clip_subjects: list[str], settings,
              fit_linear_system, progress=None) -> dict:
    """Leave-subject-out choice of the ridge and the two temperatures (module docstring).

    clip_features : per-clip features (T_c, dy); clip_subjects : their subjects
    settings : the `TrainingSettings` (its ridge is the fallback; order, dx, du, K, seed)
    fit_linear_system : ``(features, settings) -> (pca, transition, ...)`` as in
        `solver.model` (passed in to keep this module free of the model's training)
    Returns the report: ``ridge``, ``innovation_temperature``, ``state_temperature``, the
    held-out scores per ridge and temperature, and ``calibrated`` (False with one subject).
    """
    from dataclasses import replace

    from solver.model import DEFAULT_RIDGE

    done = progress or (lambda _what: None)
    subjects = sorted(set(clip_subjects))
    ridges = RIDGE_GRID if settings.ridge is None else (float(settings.ridge),)
    k = settings.num_components
    if len(subjects) < 2:
        return {"calibrated": False, "ridge": ridges[0] if len(ridges) == 1 else DEFAULT_RIDGE,
                "innovation_temperature": 1.0, "state_temperature": 1.0,
                "innovation_shrinkage": 0.0, "state_shrinkage": 0.0,
                "innovation_components": k, "state_components": k,
                "why": f"one subject ({', '.join(subjects)}): nothing to hold out"}
    folds = []
    for s in subjects:
        train = [y for y, c in zip(clip_features, clip_subjects) if c != s]
        test = [y for y, c in zip(clip_features, clip_subjects) if c == s]
        folds.append((s, train, test))
    # 1. the ridge, by a Gaussian innovation density per fold at the best common temperature
    gauss_scores: dict[float, list] = {r: [] for r in ridges}
    fold_fits: dict[tuple[str, float], tuple] = {}
    for s, train, test in folds:
        for ridge in ridges:
            fit = fit_linear_system(train, replace(settings, ridge=ridge))
            pca, transition, residuals = fit[0], fit[1], fit[-1]
            held = np.concatenate([clip_innovations(pca.states_from_features(y), transition)
                                   for y in test])
            gauss_scores[ridge].append(gaussian_held_out_score(residuals, held))
            fold_fits[(s, ridge)] = (pca, transition, residuals)
        done(f"fold {s}")
    per_ridge = {r: best_gaussian_score(v) for r, v in gauss_scores.items()}
    ridge = max(per_ridge, key=lambda r: per_ridge[r][0])
    # 2. the component counts and temperatures of the two mixtures, at that ridge
    counts = sorted({1, k})
    grid = (len(SHRINKAGE_GRID), len(TEMPERATURE_GRID))
    innov = {c: np.zeros(grid) for c in counts}
    state = {c: np.zeros(grid) for c in counts}
    n_innov = n_state = 0
    for s, train, test in folds:
        pca, transition, residuals = fold_fits[(s, ridge)]
        held_z = np.concatenate([clip_innovations(pca.states_from_features(y), transition)
                                 for y in test])
        held_x = np.concatenate([pca.states_from_features(y) for y in test])
        train_x = np.concatenate([pca.states_from_features(y) for y in train])
        for c in counts:
            innov[c] += mixture_scores(fit_gaussian_mixture(residuals, c, settings.seed), held_z)
            state[c] += mixture_scores(fit_gaussian_mixture(train_x, c, settings.seed), held_x)
        n_innov += len(held_z)
        n_state += len(held_x)
        done(f"mixtures {s}")
    best_innov = max(counts, key=lambda c: innov[c].max())
    best_state = max(counts, key=lambda c: state[c].max())
    i_s, i_t = np.unravel_index(int(np.argmax(innov[best_innov])), grid)
    s_s, s_t = np.unravel_index(int(np.argmax(state[best_state])), grid)
    return {
        "calibrated": True,
        "subjects": subjects,
        "ridge": float(ridge),
        "innovation_components": best_innov,
        "state_components": best_state,
        "innovation_temperature": TEMPERATURE_GRID[i_t],
        "state_temperature": TEMPERATURE_GRID[s_t],
        "innovation_shrinkage": SHRINKAGE_GRID[i_s],
        "state_shrinkage": SHRINKAGE_GRID[s_s],
        "shrinkages": list(SHRINKAGE_GRID),
        "held_out_innovation_ll_per_ridge": {str(r): v[0] for r, v in per_ridge.items()},
        "gaussian_temperature_per_ridge": {str(r): v[1] for r, v in per_ridge.items()},
        "temperatures": list(TEMPERATURE_GRID),
        "held_out_innovation_ll": {str(c): (v / max(n_innov, 1)).tolist()
                                   for c, v in innov.items()},
        "held_out_state_ll": {str(c): (v / max(n_state, 1)).tolist() for c, v in state.items()},
    }
