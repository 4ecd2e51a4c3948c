"""Markers merged into one image blob: which marker a merged blob's point was given to, and
which marker it hides.

Two spots closer than about their two radii come out of blob detection as one blob (or as
none, if the merged shape is not round enough). The point triangulated from a merged blob lies
between the two markers, so it belongs to neither exactly, and the marker it hides is not
missing from the scene, only from the image. The labeller cannot tell which of the two the
point is from its position alone; the body's prediction says where the hidden marker should
be. `merged_pairs` names the merges from that: a labelled marker whose blob, in either view,
reaches a marker the labeller left unlabelled (its predicted pixel within the blob's own
radius plus a single spot's, the view's median blob radius) and lies nearer that marker's
predicted pixel than its own may have been given a merged blob's point, or the other
marker's; the unlabelled one is the marker it hides. The labeller does not guess between
them: it withholds the label (`capture.labelling.Labeller.label`).

Measured (`bench.cameras.bench_labelling`, BENCHMARKS.md, issue 19): on the dense set, side-on,
withholding every label whose blob reaches an unlabelled marker took labels right from 96.7
to 98.2 % and present from 96.1 to 92.2 %; only those nearer the other marker's prediction
than their own, to 98.8 % and 95.3 %. Requiring a blob larger than the view's median
(1.1-1.4 times its radius) withheld almost none: the merges that mislead are spots nearly on
top of each other, or a marker hidden beside its neighbour. Pure functions over arrays;
pixels are undistorted pixels of the two views (`capture.triangulation`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["blob_radii_px", "merged_pairs"]


def blob_radii_px(areas_px: np.ndarray) -> np.ndarray:
    """(N,) each blob's equivalent radius, pixels: the disc of its area."""
    return np.sqrt(np.asarray(areas_px, dtype=float) / np.pi)


def merged_pairs(point_of_marker: np.ndarray, point_blobs: tuple[np.ndarray, np.ndarray],
                 blobs_px: tuple[np.ndarray, np.ndarray],
                 radii_px: tuple[np.ndarray, np.ndarray], expected_px: np.ndarray
                 ) -> list[tuple[int, int]]:
    """(assigned, hidden) marker index pairs of one frame (module docstring).

    point_of_marker : (M,) int, each marker's point, -1 for none (`Labeller.label`)
    point_blobs : each view's (P,) blob index of every point (`Correspondences.index0`,
        ``index1``)
    blobs_px, radii_px : each view's (N_v, 2) blob centroids and (N_v,) radii
    expected_px : (2, M, 2) each marker's predicted pixel in each view, NaN where unknown
    A hidden marker is named once, with the labelled marker whose blob is nearest it.
    """
    of = np.asarray(point_of_marker)
    labelled = np.flatnonzero(of >= 0)
    hidden = np.flatnonzero(of < 0)
    if not len(labelled) or not len(hidden):
        return []
    best = np.full(len(hidden), np.inf)
    owner = np.full(len(hidden), -1)
    for view in range(2):
        radii = np.asarray(radii_px[view], dtype=float)
        if not len(radii):
            continue
        blob = np.asarray(point_blobs[view])[of[labelled]]                    # (L,)
        centres = np.asarray(blobs_px[view], dtype=float)[blob]             # (L, 2)
        reach = radii[blob] + np.median(radii)                              # (L,)
        d = np.linalg.norm(expected_px[view][hidden][:, None] - centres[None], axis=2)
        own = np.linalg.norm(expected_px[view][labelled] - centres, axis=1)   # (L,)
        d = np.where(d < np.nan_to_num(own, nan=np.inf)[None], d, np.inf)
        d = np.where(np.isnan(d), np.inf, d) / reach[None]                  # (H, L)
        nearest = np.argmin(d, axis=1)
        closer = d[np.arange(len(hidden)), nearest] < np.minimum(best, 1.0)
        best = np.where(closer, d[np.arange(len(hidden)), nearest], best)
        owner = np.where(closer, labelled[nearest], owner)
    return [(int(a), int(h)) for a, h in zip(owner, hidden) if a >= 0]
