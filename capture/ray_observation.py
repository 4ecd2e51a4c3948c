"""A marker seen as rays, not as a point: what a merged blob tells the live solver.

A marker whose spot merges with another's in one view has no point of its own: the merged
blob's point lies between the two markers and is neither's (`capture.merges`). But each view
still says where the marker is across its line of sight. In the view where it merged, the
marker lies within the merged blob, on the ray through the blob's centre to within the
blob's size; in a view where its spot stands alone, on the ray through its own spot to
within the spot's noise. Each ray is a Gaussian in the two directions across it and says
nothing along it, so its information is ``(I - d d^T) / sigma^2`` (rank 2), with ``sigma``
the pixel scale at the marker's distance, ``sigma_px z / f``. Rays add as information.
`solver.horizon.RecedingHorizon.step` takes such observations (``information_m2``).

Measured (BENCHMARKS.md, issue 19, session 17; `bench.cameras.bench_body_prediction`, every
label right): giving the solver the merged markers of the side-on walks as their blobs' rays,
not dropping them, takes the dense jittered set's one-frame prediction of those markers from
29 / 92 to 15 / 32 mm (median / 90th percentile).

Pure functions, world frame, metres.
"""

from __future__ import annotations

import numpy as np

__all__ = ["pixel_rays", "rays_information"]


def pixel_rays(camera, pixels_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The camera's optical centre (3,) and the unit directions (N, 3) of the rays through
    its undistorted pixels (N, 2) (`capture.camera_model.CameraCalibration`), world frame."""
    pixels = np.asarray(pixels_px, dtype=float).reshape(-1, 2)
    homogeneous = np.concatenate([pixels, np.ones((len(pixels), 1))], axis=1)
    directions = np.linalg.solve(camera.matrix, homogeneous.T).T @ camera.rotation_matrix
    return camera.centre_world_m, directions / np.linalg.norm(directions, axis=1,
                                                              keepdims=True)


def rays_information(origins_m: np.ndarray, directions: np.ndarray, across_sigma_m: np.ndarray,
                     near_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A marker seen along V rays (module docstring): origins (V, 3), unit directions (V, 3)
    and each ray's scale across it (V,), metres -> its information (3, 3), 1/m², and a point
    of the observation (3,): the rays' least-squares meeting point, and along any direction
    they leave unseen (one ray, or parallel ones) the point nearest ``near_m`` (3,), the
    body's prediction (so that an arrival test's error lies across the rays)."""
    origins = np.asarray(origins_m, dtype=float).reshape(-1, 3)
    d = np.asarray(directions, dtype=float).reshape(-1, 3)
    weight = 1.0 / np.asarray(across_sigma_m, dtype=float).reshape(-1) ** 2
    across = np.eye(3)[None] - d[:, :, None] * d[:, None, :]             # (V, 3, 3)
    information = np.einsum("v,vij->ij", weight, across)
    pull = np.einsum("v,vij,vj->i", weight, across, origins)
    near = np.asarray(near_m, dtype=float)
    # minimise (x - near)^T N N^T (x - near) too, N the unseen directions: a full-rank solve
    values, vectors = np.linalg.eigh(information)
    unseen = vectors[:, values <= 1e-9 * values.max()]
    fill = unseen @ unseen.T
    point = np.linalg.solve(information + fill, pull + fill @ near)
    return information, point
