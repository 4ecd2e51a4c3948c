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

In the two-camera pipeline (`blob_observations`) a marker left unlabelled in a tracking frame
is given a blob's ray only where the blob is certain to be its own. In each view its
candidates are the blobs within its gate (the labeller's search distance, which grows while
the marker is lost; in pixels at the prediction's distance) plus the blob's reach (its radius
plus the view's median one, as `capture.merges` reaches) of its predicted pixel. A blob is
the marker's when it is its only candidate, no other unlabelled marker's candidate, holds the
predicted pixel within its reach, and no kept label's point was made of it. The marker is
then seen within that reach across the ray (half of it, one standard deviation: a marker
anywhere within a disc spreads half its radius per axis). A wrong ray pulls the body onto a
neighbour, so a marker whose prediction could be one of two blobs is given none: a marker
long lost, whose gate has grown, or one among a hand's close markers.

Measured in the loop (BENCHMARKS.md, issue 19, session 18; `bench.cameras.bench_labelling`,
labels right / present, against the same code without rays in the same run): six markers
clean 99.77 / 96.4 -> 99.85 / 98.3 %, jittered 99.72 / 92.1 -> 99.70 / 94.2 %; the dense set
99.36 / 96.4 -> 99.39 / 96.4 % and 92.23 / 82.2 -> 92.19 / 81.9 %. Nearest-blob rays without
the certainty (session 17) gave the dense clean takes 93.2 % present: 7.4 % of their rays
went through a neighbour's spot.

Pure functions, world frame, metres.
"""

from __future__ import annotations

import numpy as np

__all__ = ["pixel_rays", "rays_information", "blob_observations"]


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


def blob_observations(cameras, blobs_px, radii_px, expected_world_m: np.ndarray,
                      expected_px: np.ndarray, markers: np.ndarray, gates_m: np.ndarray,
                      claimed_blobs=None) -> tuple[np.ndarray, np.ndarray]:
    """``markers`` (indices) seen along the rays of their blobs where the blob is certain
    (module docstring): their points (M, 3) and information (M, 3, 3), NaN rows for the
    other markers and for those with no certain blob in either view.

    cameras : the two `capture.camera_model.CameraCalibration`
    blobs_px, radii_px : each view's (N_v, 2) undistorted blob centroids and (N_v,) radii
    expected_world_m : (M, 3) the body's predicted markers; expected_px : (2, M, 2) their
        pixels in each view
    gates_m : (M,) how far each marker may lie from its prediction (the labeller's gates)
    claimed_blobs : each view's (N_v,) bool, the blobs a kept label's point was made of
        (that marker's, so no other's ray), or None: none
    """
    expected_world_m = np.asarray(expected_world_m, dtype=float)
    m = len(expected_world_m)
    points, information = np.full((m, 3), np.nan), np.full((m, 3, 3), np.nan)
    asked = np.zeros(m, dtype=bool)
    asked[np.asarray(markers, dtype=np.int64)] = True
    asked = np.flatnonzero(asked & ~np.isnan(expected_world_m).any(axis=1))        # (A,)
    world = expected_world_m[asked]
    if not len(asked):
        return points, information
    rays = []
    for view, (cam, blobs, radii, expected) in enumerate(zip(cameras, blobs_px, radii_px,
                                                            expected_px)):
        radii = np.asarray(radii, dtype=float)
        if not len(radii):
            continue
        blobs = np.asarray(blobs, dtype=float)
        reach_px = radii + np.median(radii)                                   # (N,)
        distance_m = np.linalg.norm(world - cam.centre_world_m, axis=1)
        gate_px = cam.matrix[0, 0] * np.asarray(gates_m, dtype=float)[asked] / distance_m
        d = np.linalg.norm(np.asarray(expected)[asked][:, None] - blobs[None], axis=2)  # (A, N)
        d = np.where(np.isnan(d), np.inf, d)
        candidate = d < gate_px[:, None] + reach_px[None]
        blob = np.argmax(candidate, axis=1)
        certain = ((candidate.sum(axis=1) == 1) & (candidate.sum(axis=0)[blob] == 1)
                   & (d[np.arange(len(asked)), blob] < reach_px[blob]))
        if claimed_blobs is not None and claimed_blobs[view] is not None:
            certain &= ~np.asarray(claimed_blobs[view], dtype=bool)[blob]
        origin, directions = pixel_rays(cam, blobs[blob])
        rays.append((certain, origin, directions, 0.5 * reach_px[blob] / cam.matrix[0, 0]))
    for j, k in enumerate(asked):
        seen = [(o, d[j], s[j]) for certain, o, d, s in rays if certain[j]]
        if not seen:
            continue
        origins = np.array([o for o, _, _ in seen])
        sigmas = np.array([s * np.linalg.norm(world[j] - o) for o, _, s in seen])
        information[k], points[k] = rays_information(origins, np.array([d for _, d, _ in seen]),
                                                      sigmas, world[j])
    return points, information
