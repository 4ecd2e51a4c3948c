"""Gates that allow for the triangulated points' own noise, measured at the bootstrap.

A triangulated point is off its marker by the blobs' noise carried through the two cameras'
geometry: a pixel of centroid noise on the issue-19 rig (cameras 4 m away, 1.5 m apart) is
2.5 cm of depth error and a few millimetres across the views. The labeller's gates
(`capture.labelling.LabellerSettings.gate_m`, 5 cm, and its growth) are sized for the
markers' motion between two frames. A tracked marker's residual, its point minus its
constant-velocity prediction from its last two points, carries the noise of three points:
``x_t - 2 x_{t-1} + x_{t-2}``, `PREDICTION_NOISE_FACTOR` (six) times a point's variance. At
2.5 cm that is 6 cm along the depth, and a 5 cm gate refuses a good point in two frames in
five.

**Measured where the truth stands still.** In the bootstrap's rest pose each marker stands,
so the second differences of its points over three frames in a row are the noise's: six
times a point's variance, and next to nothing of a slow sway (`rest_noise_covariance`, pooled
over the markers: a 3 x 3 covariance, metres²). Its scale ``sigma`` is the root of its mean
diagonal (the RMS over the axes).

**The gate** (`noise_gates_m`) adds the residual's noise to the motion's gate in quadrature:
``sqrt(g² + (NOISE_SIGMAS sqrt(6) sigma)²)``, three scales as the correspondence
tolerances take (`capture.blob_noise.NOISE_SIGMAS`). But a gate wider than half the distance to the
marker's nearest neighbour in the rest pose reaches that neighbour's point whenever its own is
missing, and a neighbour that near, along the noise, cannot be told from it in one frame. So a
gate grows only up to that half, and never shrinks below the motion's. On the issue-19 rig at
1 px (17-19 mm of noise, RMS over the axes) the six joint-centre markers, 54-74 cm from their
nearest neighbours, get about 13 cm; the 41 dense markers, 6.5-21 cm from theirs (median
12 cm), at most half that.

**The distance checks** (`capture.distance_bounds`: two markers on one bone keep their
distance; a pair out of its bounds by more than `LabellerSettings.pair_tolerance_m`, 1 cm,
loses one of its labels) measure a distance between two noisy points: its noise, ``sqrt(2)``
points' along the line between them, is added to the slack in quadrature
(`distance_tolerance_m`). At 1 px on the issue-19 rig the slack is 7-8 cm, and a dense marker
set, whose neighbours' distances were checked to a centimetre, keeps most of its labels.

**The correspondence** (`capture.stereo_pipeline`) prefers the pairs whose point lies near a
predicted marker, a point `StereoSettings.prior_scale_m` (5 cm) away costing one epipolar
tolerance; the same residual's noise is added to that scale in quadrature
(`prediction_noise_m`).

Measured (BENCHMARKS.md, issue 19, session 16; `bench.cameras.bench_labelling`, held-out
walks side-on, labels right / present): with a pixel of blob noise, six markers 98.89 / 54.3
-> 99.75 / 89.8 %, dense 89.89 / 54.2 -> 92.30 / 81.2 %. The clean takes' noise measures 0
and their labels do not change; nor do issue 7's front view's (`bench.cameras.bench_capture`,
whose damaged images' noise is far below a millimetre). Tried there and not kept: gates
widened for every marker without the cap (dense 83.9 % right), and gating in the noise's
metric, an ellipsoid along the depth (dense 73.3 %): side-on, the body's two sides differ
mostly in depth, and in that metric the left and right wrists stand closer than their noise.

Pure functions, metres.
"""

from __future__ import annotations

import numpy as np

from capture.blob_noise import NOISE_SIGMAS

__all__ = ["PREDICTION_NOISE_FACTOR", "MIN_SAMPLES", "rest_noise_covariance",
           "prediction_noise_m", "distance_tolerance_m", "noise_gates_m"]

#: The variance of ``x_t - 2 x_{t-1} + x_{t-2}`` in units of one point's (1 + 4 + 1).
PREDICTION_NOISE_FACTOR = 6.0
#: Fewest second differences a measured noise needs (ten markers' over five frames; a scale
#: from 30 samples is good to about 13 %).
MIN_SAMPLES = 30


def rest_noise_covariance(rest_observed_m: np.ndarray) -> np.ndarray | None:
    """The points' noise covariance (3, 3), metres², pooled over the markers, from the
    rest-pose frames (F, M, 3) (NaN where a marker was not labelled): the second differences
    ``x_t - 2 x_{t-1} + x_{t-2}`` of each marker over three frames in a row, whose covariance
    is `PREDICTION_NOISE_FACTOR` times the noise's and holds next to nothing of a slow sway
    of the performer (a standing body is never quite still). None with fewer than
    `MIN_SAMPLES` of them."""
    x = np.asarray(rest_observed_m, dtype=float)
    d = (x[2:] - 2.0 * x[1:-1] + x[:-2]).reshape(-1, 3)
    d = d[~np.isnan(d).any(axis=1)]
    if len(d) < MIN_SAMPLES:
        return None
    return d.T @ d / (len(d) * PREDICTION_NOISE_FACTOR)


def _point_noise_m(noise_covariance_m2: np.ndarray | None) -> float:
    """A point's noise scale (m): the RMS over the axes of ``noise_covariance_m2`` (3, 3); 0
    without one."""
    if noise_covariance_m2 is None:
        return 0.0
    return float(np.sqrt(np.trace(noise_covariance_m2) / 3.0))


def prediction_noise_m(noise_covariance_m2: np.ndarray | None) -> float:
    """The scale (m) of a constant-velocity residual's noise: ``sqrt(PREDICTION_NOISE_FACTOR)``
    times a point's (`_point_noise_m`); 0 without a measured noise."""
    return float(np.sqrt(PREDICTION_NOISE_FACTOR)) * _point_noise_m(noise_covariance_m2)


def distance_tolerance_m(base_m: float, noise_covariance_m2: np.ndarray | None) -> float:
    """The slack (m) of the distance bounds between markers (`capture.distance_bounds`):
    ``base_m`` with `NOISE_SIGMAS` scales of a distance's noise added in quadrature. A distance
    between two points carries both points' noise along the line between them, ``sqrt(2)``
    times a point's scale (`_point_noise_m`); ``base_m`` alone without a measured noise."""
    sigma = np.sqrt(2.0) * _point_noise_m(noise_covariance_m2)
    return float(np.hypot(base_m, NOISE_SIGMAS * sigma))


def noise_gates_m(gates_m: np.ndarray, noise_covariance_m2: np.ndarray | None,
                  nearest_m: np.ndarray) -> np.ndarray:
    """(M,) the motion's gates widened for the points' noise (module docstring): ``gates_m``
    (M,) the motion's; ``noise_covariance_m2`` (3, 3) or None (no widening); ``nearest_m``
    (M,) each marker's distance to its nearest neighbour in the rest pose."""
    gates = np.asarray(gates_m, dtype=float)
    if noise_covariance_m2 is None:
        return gates
    noisy = np.hypot(gates, NOISE_SIGMAS * prediction_noise_m(noise_covariance_m2))
    return np.maximum(gates, np.minimum(noisy, 0.5 * np.asarray(nearest_m, dtype=float)))
