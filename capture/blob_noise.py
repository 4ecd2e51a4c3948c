"""The blobs' centroid noise, measured on a take, and the correspondence tolerances it asks for.

A blob's centroid is off its marker's true pixel by noise (the sensor's, the spot's shape).
Two views' noises put a matched pair off each other's epipolar line: its epipolar distance
(`capture.triangulation.epipolar_distances`) is that noise across the line, a normal of scale
``sigma_px`` about zero for a right pair. `StereoSettings`'s tolerances (2 px epipolar, 1.5 px
reprojection) suit clean images. With a pixel of noise per axis in each view they lose half
the pairs (BENCHMARKS.md, issue 19).

Measured at the bootstrap (`epipolar_sigma_px`, called by `StereoMarkerPipeline`): the rest
pose's points are matched under the default tolerance, so the epipolar distances seen there
are the noise's, cut at that tolerance. The scale is the one whose normal, cut so, has their
median. The tolerances then (`noise_tolerances_px`) are `NOISE_SIGMAS` scales of the epipolar
distance, and of the reprojection error a view carries when the two share it (``1/sqrt(2)``
of it), never below the settings'. On the bundled walk seen side-on, 1 px of jitter per axis
measures 0.98-1.02 px (six and dense markers), clean images 0.02 px.

Measured (`bench.cameras.bench_labelling`, jittered takes, labels right / present; scored as
the benchmark scored then, the takes whose bootstrap succeeded): six
98.63 / 39.7 -> 99.08 / 58.4 %, dense 92.99 / 45.9 -> 92.61 / 51.2 %; the clean takes give
the same labels. Fixed tolerances of 4.2 / 3.0 px reach about the same (63.2 and 53.0 %
present) but cost the clean six markers 0.5 point of labels right.

Pure functions.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq
from scipy.stats import norm

__all__ = ["NOISE_SIGMAS", "epipolar_sigma_px", "noise_tolerances_px"]

#: Tolerances at this many scales of the noise (a normal's 99.7 %).
NOISE_SIGMAS = 3.0


def _cut_median(sigma: float, cut: float) -> float:
    """The median of |e| for e normal of scale ``sigma`` about zero, kept where |e| < cut."""
    kept = 2.0 * norm.cdf(cut / sigma) - 1.0
    return sigma * norm.ppf(0.5 + 0.25 * kept)


def epipolar_sigma_px(distances_px: np.ndarray, cut_px: float) -> float:
    """The scale (px) of the normal whose absolute values, kept below ``cut_px``, have the
    median of ``distances_px`` (the matched pairs' epipolar distances, all below the cut);
    NaN with fewer than ten."""
    d = np.abs(np.asarray(distances_px, dtype=float).ravel())
    d = d[np.isfinite(d) & (d < cut_px)]
    if len(d) < 10:
        return float("nan")
    median = float(np.median(d))
    if median <= 0:
        return 0.0
    # the cut median grows with sigma from 0 towards cut / 2, so a root exists below that
    if median >= _cut_median(1e3 * cut_px, cut_px):
        return float("inf")
    return float(brentq(lambda s: _cut_median(s, cut_px) - median, median * 1e-3,
                        1e3 * cut_px))


def noise_tolerances_px(sigma_px: float, epipolar_tol_px: float,
                        reprojection_tol_px: float) -> tuple[float, float]:
    """(epipolar, reprojection) tolerances for blob noise of epipolar scale ``sigma_px``:
    `NOISE_SIGMAS` scales of the epipolar distance and of each view's share, at least the
    given ones (module docstring). A scale that is not a finite number keeps them."""
    if not np.isfinite(sigma_px):
        return epipolar_tol_px, reprojection_tol_px
    return (max(epipolar_tol_px, NOISE_SIGMAS * sigma_px),
            max(reprojection_tol_px, NOISE_SIGMAS * sigma_px / np.sqrt(2.0)))
