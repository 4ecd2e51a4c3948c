"""Measured markers' likelihood (issue 17): each marker is either a measurement of its point
on the body with Gaussian noise of a scale sigma_i in metres, estimated from the marker's own
track, or an outlier (a swapped label, a ghost) anywhere in the capture volume:

    p(m_i | body) = (1 - OUTLIER_RATE) N(m_i; p_i(body), sigma_i^2 I)
                    + OUTLIER_RATE / OUTLIER_VOLUME_M3.

The solver takes this mixture by EM: as a frame arrives, each marker's probability of being a
measurement (`inlier_probability`) is taken from its prediction error (the observed position
against the solver's warm start) under the predictive covariance ``S = sigma^2 I + J P J^T``
(P the warm start's uncertainty given the model and the window's older markers); the marker's
residual is then weighted by that probability over sigma_i^2. A swap or a ghost far outside
what the body could do loses its pull; a foot that swings faster than predicted, whose
predictive covariance is wide, keeps it.

sigma_i, the measurement noise (`robust_sigma_m`), is what the marker's own recent track
shows: the residual of each sample against the cubic through the four before it, i.e. its
fourth difference, which holds 70 sigma^2 of white noise and next to nothing of a smooth
motion at the model's rate, taken as a robust scale (the median of |d|^2 over the recent
frames divided by the median of a chi-square with 3 degrees of freedom, so a swap or ghost
does not move it). It needs no solve: a solver's own residuals would feed its misfit back
into the scale. Clean markers settle at `SIGMA_FLOOR_M` and are fitted closely; noisy ones
settle at their noise and are filtered by the prior.
"""

from __future__ import annotations

import numpy as np

from solver.kernels import gaussian_log_density_3d

#: The floor of a marker's noise scale: the stereo pipeline's measured triangulation error
#: (BENCHMARKS.md, capture: 0.78 mm RMS for six markers, 1.32 mm for 41), rounded up.
SIGMA_FLOOR_M = 0.0015
#: A marker's noise scale before `MIN_FRAMES` fourth differences of its track are in: the
#: README's stated accuracy of a worn marker (1 cm off its marker-set offset is typical).
DEFAULT_SIGMA_M = 0.01
#: Samples a robust scale needs.
MIN_FRAMES = 5
#: The fourth difference's coefficients: white noise of variance s^2 gives it sum(c^2) s^2.
FOURTH_DIFFERENCE = np.array([1.0, -4.0, 6.0, -4.0, 1.0])
#: Median of the chi-square distribution with 3 degrees of freedom: |r|^2 / sigma^2 of a
#: 3-D Gaussian residual.
CHI2_3_MEDIAN = 2.365973884375338
#: The prior share of marker-frames that are outliers (swapped labels, ghosts): a design
#: value, not measured (BENCHMARKS.md: the damaged benchmark swaps 2 % of the frames).
OUTLIER_RATE = 0.05
#: The volume an outlier may lie anywhere in (m^3): a 2 m cube about the performer.
OUTLIER_VOLUME_M3 = 8.0
#: A partial observation's scale (m) along what it does not see (a blob's ray: its depth),
#: for the arrival test alone: half the outlier volume's side, so the test is as vague there
#: as the volume a marker may lie in.
VAGUE_OBSERVATION_M = 0.5 * OUTLIER_VOLUME_M3 ** (1.0 / 3.0)


def nan_median(a: np.ndarray, axis: int) -> np.ndarray:
    """The median along ``axis`` of a 2-D array over its non-NaN entries (NaN where there are
    none): `numpy.nanmedian`'s answer at a fraction of its cost on small arrays."""
    a = np.moveaxis(np.asarray(a, dtype=float), axis, -1)
    count = np.sum(~np.isnan(a), axis=-1)
    ordered = np.sort(a, axis=-1)                                        # NaN sort last
    lo = np.take_along_axis(ordered, np.maximum((count - 1) // 2, 0)[..., None], -1)[..., 0]
    hi = np.take_along_axis(ordered, np.maximum(count // 2, 0)[..., None], -1)[..., 0]
    return np.where(count > 0, 0.5 * (lo + hi), np.nan)


def robust_scale_m(residuals_m: np.ndarray) -> np.ndarray:
    """Per-marker per-coordinate scale (M,) of recent 3-D residuals (N, M, 3), NaN = not seen:
    sqrt(median |r|^2 / median chi-square(3)); NaN where fewer than `MIN_FRAMES` are seen."""
    residuals_m = np.asarray(residuals_m, dtype=float)
    sq = np.sum(residuals_m * residuals_m, axis=-1)                      # (N, M), NaN
    scale = np.full(sq.shape[1], np.nan)
    enough = np.sum(~np.isnan(sq), axis=0) >= MIN_FRAMES
    if enough.any():
        scale[enough] = np.sqrt(nan_median(sq[:, enough], axis=0) / CHI2_3_MEDIAN)
    return scale


def robust_sigma_m(markers_m: np.ndarray) -> np.ndarray:
    """Per-marker noise scale (M,) in metres from a recent stretch of the marker track
    (N, M, 3), NaN = not seen (module docstring); NaN for a marker with fewer than
    `MIN_FRAMES` fourth differences (its last scale, or `DEFAULT_SIGMA_M`, stands)."""
    markers_m = np.asarray(markers_m, dtype=float)
    if len(markers_m) < len(FOURTH_DIFFERENCE) + MIN_FRAMES - 1:
        return np.full(markers_m.shape[1], np.nan)
    diff = np.diff(markers_m, n=4, axis=0) / np.sqrt(np.sum(FOURTH_DIFFERENCE ** 2))
    return np.maximum(robust_scale_m(diff), SIGMA_FLOOR_M)


def observation_whitening(information_m2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Markers observed other than as points (a merged blob's ray, rank 2; two rays; any
    Gaussian): their information (N, 3, 3), 1/m², symmetric and positive semi-definite ->
    the whitening W (N, 3, 3), symmetric with W W = information (the residual ``W (p -
    point)`` is the observation's negative log-density, halved and rooted), and the
    covariance (N, 3, 3) of the arrival test, `VAGUE_OBSERVATION_M` along any direction the
    observation does not see. ValueError for a matrix not symmetric or with a negative
    eigenvalue."""
    info = np.asarray(information_m2, dtype=float).reshape(-1, 3, 3)
    if not np.all(np.isfinite(info)):
        raise ValueError("an observation's information must be finite")
    scale = np.abs(info).max(axis=(1, 2), initial=0.0)
    if not np.allclose(info, np.swapaxes(info, 1, 2), rtol=0.0, atol=1e-9 * scale.max(
            initial=1.0)):
        raise ValueError("an observation's information must be symmetric")
    w, v = np.linalg.eigh(info)
    if np.any(w < -1e-9 * scale[:, None]):
        raise ValueError("an observation's information must be positive semi-definite")
    w = np.maximum(w, 0.0)
    whitening = np.einsum("nik,nk,njk->nij", v, np.sqrt(w), v)
    covariance = np.einsum("nik,nk,njk->nij", v,
                           1.0 / np.maximum(w, VAGUE_OBSERVATION_M ** -2), v)
    return whitening, covariance


def isotropic(sigma_m: np.ndarray) -> np.ndarray:
    """(N, 3, 3) covariances sigma^2 I of noise scales (N,) m."""
    return (np.asarray(sigma_m, dtype=float) ** 2)[:, None, None] * np.eye(3)


def _log_measurement_and_outlier(error_m: np.ndarray, covariance_m2: np.ndarray
                                 ) -> tuple[np.ndarray, float]:
    """log of the mixture's two parts for errors (N, 3) under covariances (N, 3, 3): the
    measurement's (N,) and the outlier's, per m^3 (module docstring)."""
    log_in = np.log1p(-OUTLIER_RATE) + gaussian_log_density_3d(
        np.ascontiguousarray(error_m, dtype=float), np.ascontiguousarray(covariance_m2,
                                                                          dtype=float))
    return log_in, float(np.log(OUTLIER_RATE / OUTLIER_VOLUME_M3))


def marker_log_likelihood(error_m: np.ndarray, sigma_m: np.ndarray) -> np.ndarray:
    """(N,) log p of markers (N, 3 errors from their body points, noise scales (N,) m) under
    the measurement-or-outlier mixture (module docstring), per m^3."""
    return np.logaddexp(*_log_measurement_and_outlier(error_m, isotropic(sigma_m)))


def inlier_probability(error_m: np.ndarray, predictive_m2: np.ndarray) -> np.ndarray:
    """(N,) posterior probability that markers with prediction errors (N, 3) under predictive
    covariances (N, 3, 3) are measurements, not outliers (module docstring)."""
    log_in, log_out = _log_measurement_and_outlier(error_m, predictive_m2)
    return 1.0 / (1.0 + np.exp(np.clip(log_out - log_in, -700.0, 700.0)))
