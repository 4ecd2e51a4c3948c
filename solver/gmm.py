"""Gaussian mixtures: fitted with scikit-learn's EM at training time, evaluated in numpy.

The mixture is ``p(v) = sum_k weights[k] N(v; means[k], covariances[k])`` (paper Eq. 14).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Added to every covariance diagonal by EM, relative to the data's mean variance, so that a
#: component on a few nearly collinear frames stays invertible.
RELATIVE_COVARIANCE_FLOOR = 1e-6


@dataclass(frozen=True, eq=False)
class GaussianMixture:
    """weights (K,), means (K, d), covariances (K, d, d). ``d`` may be 0 (no controls).
    ``precisions`` (K, d, d), the inverse covariances, are derived once."""

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray

    def __post_init__(self):
        k, d = np.shape(self.means)
        if np.shape(self.weights) != (k,) or np.shape(self.covariances) != (k, d, d):
            raise ValueError("weights, means and covariances disagree on shape")
        if k == 0 or not np.isclose(np.sum(self.weights), 1.0) or np.any(
                np.asarray(self.weights) < 0):
            raise ValueError("mixture weights must be non-negative and sum to 1")
        for name in ("weights", "means", "covariances"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        # Whitening factors: L_k^{-1} with covariances[k] = L_k L_k^T.
        chol = np.linalg.cholesky(self.covariances) if d else np.zeros((k, 0, 0))
        object.__setattr__(self, "_chol", chol)
        eye = np.eye(d)
        inv_chol = np.linalg.solve(chol, eye) if d else chol
        object.__setattr__(self, "_inv_chol", inv_chol)
        object.__setattr__(self, "precisions", np.swapaxes(inv_chol, -1, -2) @ inv_chol)
        object.__setattr__(self, "_log_det", 2.0 * np.sum(
            np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1))

    @property
    def num_components(self) -> int:
        return len(self.weights)

    @property
    def dim(self) -> int:
        return self.means.shape[1]

    def moments(self) -> tuple[np.ndarray, np.ndarray]:
        """The mixture's mean (d,) and covariance (d, d)."""
        mean = self.weights @ self.means
        spread = self.means - mean
        cov = np.einsum("k,kab->ab", self.weights, self.covariances) + \
            np.einsum("k,ka,kb->ab", self.weights, spread, spread)
        return mean, cov

    def component_log_densities(self, v: np.ndarray) -> np.ndarray:
        """``log(weights[k] N(v; means[k], covariances[k]))``. v: (..., d) -> (..., K)."""
        v = np.asarray(v, dtype=float)
        diff = v[..., None, :] - self.means                                  # (..., K, d)
        white = np.einsum("kab,...kb->...ka", self._inv_chol, diff)        # (..., K, d)
        maha = np.sum(white * white, axis=-1)
        return (np.log(self.weights) - 0.5 * (maha + self._log_det
                                              + self.dim * np.log(2 * np.pi)))

    def log_density(self, v: np.ndarray) -> np.ndarray:
        """``log p(v)``. v: (..., d) -> (...)."""
        c = self.component_log_densities(v)
        top = np.max(c, axis=-1, keepdims=True)
        return top[..., 0] + np.log(np.sum(np.exp(c - top), axis=-1))

    def responsibilities(self, v: np.ndarray) -> np.ndarray:
        """Posterior component probabilities. v: (..., d) -> (..., K)."""
        c = self.component_log_densities(v)
        c = c - np.max(c, axis=-1, keepdims=True)
        e = np.exp(c)
        return e / np.sum(e, axis=-1, keepdims=True)


def supported_components(num_samples: int, dim: int, wanted: int) -> int:
    """The most components, up to ``wanted``, that ``num_samples`` samples in ``dim``
    dimensions can fit (each full-covariance Gaussian needs ``dim + 1``); at least 1."""
    return max(1, min(int(wanted), int(num_samples) // (int(dim) + 1)))


def fit_gaussian_mixture(data: np.ndarray, num_components: int, seed: int = 0
                         ) -> GaussianMixture:
    """EM fit (scikit-learn, full covariances, k-means initialisation). data: (N, d)."""
    data = np.asarray(data, dtype=float)
    n, d = data.shape
    if d == 0:
        return GaussianMixture(np.ones(1), np.zeros((1, 0)), np.zeros((1, 0, 0)))
    if n < num_components * (d + 1):
        raise ValueError(f"{n} samples are too few for {num_components} components in {d} "
                         "dimensions")
    from sklearn.mixture import GaussianMixture as SkMixture

    floor = RELATIVE_COVARIANCE_FLOOR * float(np.mean(np.var(data, axis=0))) + 1e-12
    fit = SkMixture(n_components=num_components, covariance_type="full", reg_covar=floor,
                    random_state=seed, max_iter=200, n_init=1).fit(data)
    return GaussianMixture(fit.weights_ / np.sum(fit.weights_), fit.means_, fit.covariances_)
