"""Gates widened for the triangulated points' noise (`capture.gating`): the noise measured on
the rest pose, the widening capped at half the nearest neighbour, and a six-marker labeller
that keeps its markers through depth noise a motion-sized gate refuses."""

from __future__ import annotations

import numpy as np
import pytest

from capture.blob_noise import NOISE_SIGMAS
from capture.gating import (PREDICTION_NOISE_FACTOR, distance_tolerance_m, noise_gates_m,
                            prediction_noise_m, rest_noise_covariance)
from capture.labelling import Labeller
from capture.rest_pose_fit import rest_pose_markers
from runtime.types.marker_set import load_marker_set
from solver.rotations import yaw_matrix
from conftest import REPO_ROOT

RNG = np.random.default_rng(16)
#: A side-on rig's noise: 2.5 cm along the depth (world x here), 5 mm across.
NOISE_SD_M = np.array([0.025, 0.005, 0.005])


def _rotated_covariance() -> np.ndarray:
    r = yaw_matrix(0.4)
    return r @ np.diag(NOISE_SD_M ** 2) @ r.T


def test_rest_noise_covariance_is_the_noise_not_the_performers_sway():
    cov = _rotated_covariance()
    means = RNG.uniform(-1, 1, (40, 3))
    frames = means + RNG.multivariate_normal(np.zeros(3), cov, (30, 40))
    frames[:, 5] = np.nan                              # never labelled
    frames[::2, 6] = np.nan                            # never three frames in a row
    np.testing.assert_allclose(rest_noise_covariance(frames), cov,
                               atol=0.1 * NOISE_SD_M[0] ** 2)
    t = np.arange(30)[:, None, None] / 30.0            # seconds, at 30 fps
    sway = 0.02 * np.sin(2 * np.pi * t) * np.array([1.0, 0.0, 1.0])      # 2 cm at 1 Hz
    np.testing.assert_allclose(rest_noise_covariance(frames + sway), cov,
                               atol=0.1 * NOISE_SD_M[0] ** 2)
    swaying = (frames + sway)[:, 7:]                   # the markers labelled in every frame
    deviations = (swaying - swaying.mean(axis=0)).reshape(-1, 3)
    scatter = np.mean(np.sum(deviations ** 2, axis=1))             # what the scatter says
    assert scatter > 1.3 * np.trace(cov)
    assert rest_noise_covariance(frames[:3, :12]) is None           # 12 differences < 30


def test_gates_grow_with_the_noise_up_to_half_the_nearest_neighbour_never_shrinking():
    gates = np.array([0.05, 0.05, 0.08, 0.05])
    nearest = np.array([0.40, 0.08, 0.40, 0.06])
    np.testing.assert_array_equal(noise_gates_m(gates, None, nearest), gates)
    np.testing.assert_allclose(noise_gates_m(gates, np.eye(3) * 1e-10, nearest), gates,
                               rtol=1e-4)
    cov = _rotated_covariance()
    sigma = np.sqrt(np.trace(cov) / 3)
    widened = np.hypot(gates, NOISE_SIGMAS * np.sqrt(PREDICTION_NOISE_FACTOR) * sigma)
    np.testing.assert_allclose(noise_gates_m(gates, cov, nearest),
                               [widened[0], 0.05, widened[2], 0.05])


def test_the_distance_slack_allows_for_both_points_noise():
    cov = _rotated_covariance()
    a, b = RNG.multivariate_normal(np.zeros(3), cov, (2, 20000))
    direction = np.array([0.6, 0.0, 0.8])                          # any unit direction
    spread = np.std((a - b) @ direction)          # a 1 m distance's noise: along the line
    rms_axes = np.sqrt(np.mean(np.var(a - b, axis=0)))             # RMS over the axes
    slack = distance_tolerance_m(0.01, cov)
    assert slack == pytest.approx(np.hypot(0.01, NOISE_SIGMAS * rms_axes), rel=0.03)
    assert NOISE_SIGMAS * spread < slack
    assert distance_tolerance_m(0.01, None) == 0.01


def test_the_prediction_noise_is_three_points_noise():
    cov = _rotated_covariance()
    x = RNG.multivariate_normal(np.zeros(3), cov, (20000, 3))     # three points' noise
    residual = x[:, 0] - 2 * x[:, 1] + x[:, 2]
    measured = np.sqrt(np.mean(residual ** 2))                      # RMS over the axes
    assert prediction_noise_m(cov) == pytest.approx(measured, rel=0.02)
    assert prediction_noise_m(None) == 0.0


def _walk(labeller, rest, noise: bool, frames: int = 90) -> tuple[int, int, int]:
    """(right, labelled, frames x markers after the bootstrap) of a walk with the rig's depth
    noise on every point; ``noise``: the gates allow for it (else the motion's alone)."""
    start = rest @ yaw_matrix(-1.0).T + [0.3, 0.0, 1.2]
    velocity = np.array([0.02, 0.0, 0.03])             # metres per frame, a walk
    right = labelled = total = 0
    for frame in range(frames):
        truth = start + velocity * max(0, frame - 15)
        points = truth + RNG.normal(0, 1, truth.shape) * NOISE_SD_M
        result = labeller.label(points[RNG.permutation(len(points))], round(frame * 1e9 / 30))
        if not noise:
            labeller.noise_covariance_m2 = None
        if result.bootstrapping:
            continue
        got = ~np.isnan(result.positions_world_m[:, 0])
        near = np.linalg.norm(result.positions_world_m - points, axis=1) < 1e-9
        right += int(np.sum(got & near))
        labelled += int(got.sum())
        total += len(rest)
    return right, labelled, total


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_six_markers_stay_labelled_through_depth_noise(cmu, seed):
    skeleton = cmu[0].skeleton
    RNG.bit_generator.state = np.random.default_rng(seed).bit_generator.state
    markers = load_marker_set(REPO_ROOT / "recordings" / "markersets" /
                              "six_joint_centres.toml", skeleton)
    rest = rest_pose_markers(skeleton, markers)
    state = RNG.bit_generator.state
    right, labelled, total = _walk(Labeller(markers.names, rest), rest, noise=True)
    assert right == labelled and labelled >= 0.95 * total
    RNG.bit_generator.state = state                    # the same noise, motion-sized gates
    right_0, _, _ = _walk(Labeller(markers.names, rest), rest, noise=False)
    print(f"right / labelled / marker-frames: {right} / {labelled} / {total} with the noise, "
          f"{right_0} right without")
    assert right_0 < 0.9 * total
