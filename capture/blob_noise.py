"""The blobs' centroid noise, measured on a take, and the correspondence tolerances it asks for.

A blob's centroid is off its marker's true pixel by noise (the sensor's, the spot's shape).
Two views' noises put a matched pair off each other's epipolar line: its epipolar distance
(`capture.triangulation.epipolar_distances`) is that noise across the line, a normal of scale
``sigma_px`` about zero for a right pair. `StereoSettings`'s tolerances (2 px epipolar, 1.5 px
reprojection) suit clean images. With a pixel of noise per axis in each view they lose half
the pairs (BENCHMARKS.md, issue 19).

Measured on the take (`epipolar_sigma_px`, called by `StereoMarkerPipeline`). The rest pose's
points are matched under the default tolerance, so the epipolar distances seen there are the
noise's, cut at that tolerance; the scale is the one whose normal, so cut (each distance at the
tolerance it was matched under), has their median. A cut at 2 px hides the scale of a 1.5 px
noise: from the first 60 distances it comes out anywhere from 1.06 to 2.3 px (10th to 90th
percentile of a simulation; 0.94 to 2.0 px on the side-on takes of
`bench.cameras.bench_labelling`), and at 1 px of jitter a 3 px tolerance refuses 4.8 % of the
right pairs (4.6 % for a normal). So the measuring goes on, under the widened tolerance, with
the pairs of the labelled markers after the bootstrap, until `SETTLED_SAMPLES` distances
(simulated: 1.40-1.60 px). The tolerances (`noise_tolerances_px`) are `NOISE_SIGMAS` scales of
the epipolar distance, and of the reprojection error a view carries when the two share it
(``1/sqrt(2)`` of it), never below the settings'. A pixel of jitter per axis in each view is an
epipolar scale of about ``sqrt(2)`` pixels (measured on the side-on takes: 1.50 px RMS of the
right pairs' distances); clean images 0.02 px.

Measured (`bench.cameras.bench_labelling`, jittered takes, labels right / present; scored as
the benchmark scored then, the takes whose bootstrap succeeded): six
98.63 / 39.7 -> 99.08 / 58.4 %, dense 92.99 / 45.9 -> 92.61 / 51.2 %; the clean takes give
the same labels. Fixed tolerances of 4.2 / 3.0 px reach about the same (63.2 and 53.0 %
present) but cost the clean six markers 0.5 point of labels right. Measured on until settled
(session 18, with the rays of `capture.ray_observation`): six 99.70 / 94.2 -> 99.73 / 96.0 %,
dense 92.19 / 81.9 -> 91.76 / 84.9 %; the clean takes' labels unchanged.

Pure functions.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq
from scipy.special import ndtr

__all__ = ["NOISE_SIGMAS", "SETTLED_SAMPLES", "epipolar_sigma_px", "noise_tolerances_px"]

#: Tolerances at this many scales of the noise (a normal's 99.7 %).
NOISE_SIGMAS = 3.0
#: Distances after which the scale is settled and no longer measured (module docstring).
SETTLED_SAMPLES = 600
#: Fewest distances a scale is measured from.
_MIN_SAMPLES = 10


def epipolar_sigma_px(distances_px: np.ndarray, cut_px) -> float:
    """The scale (px) of the normal about zero whose absolute values, each kept below its cut
    (``cut_px``, a scalar or one per distance), have the median of ``distances_px`` (the
    matched pairs' epipolar distances): a median, so that the few wrong pairs among them do
    not count for their size. NaN with fewer than ten; infinite where the median says only
    that the scale is far above the cuts."""
    d = np.abs(np.asarray(distances_px, dtype=float).ravel())
    cuts = np.broadcast_to(np.asarray(cut_px, dtype=float), d.shape)
    keep = np.isfinite(d) & (d < cuts)
    d, cuts = d[keep], cuts[keep]
    if len(d) < _MIN_SAMPLES:
        return float("nan")
    median = float(np.median(d))
    if median <= 0:
        return 0.0

    def share_below_median(sigma: float) -> float:
        """How many of the distances a normal of this scale, each cut at its own, puts below
        the median, less a half: it falls as the scale grows."""
        kept = 2.0 * ndtr(cuts / sigma) - 1.0         # ndtr: the normal's cdf, without the
        return float(np.mean((2.0 * ndtr(np.minimum(median, cuts) / sigma) - 1.0) / kept)
                     - 0.5)                           # overhead of scipy.stats.norm

    high = 1e3 * float(cuts.max())
    if share_below_median(high) > 0:
        return float("inf")
    return float(brentq(share_below_median, median * 1e-3, high))


def noise_tolerances_px(sigma_px: float, epipolar_tol_px: float,
                        reprojection_tol_px: float) -> tuple[float, float]:
    """(epipolar, reprojection) tolerances for blob noise of epipolar scale ``sigma_px``:
    `NOISE_SIGMAS` scales of the epipolar distance and of each view's share, at least the
    given ones (module docstring). A scale that is not a finite number keeps them."""
    if not np.isfinite(sigma_px):
        return epipolar_tol_px, reprojection_tol_px
    return (max(epipolar_tol_px, NOISE_SIGMAS * sigma_px),
            max(reprojection_tol_px, NOISE_SIGMAS * sigma_px / np.sqrt(2.0)))
