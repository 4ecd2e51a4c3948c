"""Bright-marker detection: retro-reflective markers lit by the cameras' IR ring are the
brightest things in the image.

One pure function: threshold, outer contours (the connected components), then per component
the intensity-weighted sub-pixel centroid and second moments of its bounding box (all boxes'
pixels gathered at once and summed with ``np.bincount``; a box another blob reaches into is
done alone with its contour drawn as a mask, ``cv2.moments``). Pixel convention of
`capture.camera_model`: (u, v) from the top-left corner, u right, v down, a pixel's centre at
integer coordinates."""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

__all__ = ["Blobs", "detect_blobs"]


class Blobs(NamedTuple):
    """The blobs of one image, N of them.

    centroids_px : (N, 2) float64, (u, v) sub-pixel centroids (distorted pixels, as seen)
    areas_px : (N,) int64, pixels above the threshold
    roundness : (N,) float64 in [0, 1], minor over major axis of the blob's intensity-weighted
        second moments (1 for a disc, 0 for a line)
    """

    centroids_px: np.ndarray
    areas_px: np.ndarray
    roundness: np.ndarray


def detect_blobs(gray_u8: np.ndarray, threshold: int, min_area_px: int = 2,
                 max_area_px: int = 400, min_roundness: float = 0.5) -> Blobs:
    """Bright blobs of a grey image.

    gray_u8 : (H, W) uint8
    threshold : a pixel belongs to a blob when its value is > threshold (0..254)
    min_area_px, max_area_px : blobs with fewer or more pixels are dropped (noise specks;
        lamps, windows and merged markers)
    min_roundness : blobs with a smaller axis ratio (`Blobs.roundness`) are dropped
        (elongated reflections, two markers touching)

    Each centroid weighs a component's pixels with ``value - threshold``: the weight falls to
    zero at the blob's edge, so which edge pixels pass the threshold barely moves the centroid
    (a plain mean of the mask would jump by a pixel fraction with every edge pixel).
    8-connected components. Returns `Blobs`, sorted by pixel row, then u.
    """
    gray = np.asarray(gray_u8)
    if gray.dtype != np.uint8 or gray.ndim != 2:
        raise ValueError(f"expected an (H, W) uint8 image, got {gray.dtype} {gray.shape}")
    threshold = int(threshold)
    _, mask = cv2.threshold(gray, threshold, 255, cv2.THRESH_BINARY)
    # Outer contours are the components (a hole in a blob is below the threshold, so it has
    # no weight); far cheaper than labelling every pixel of a mostly black frame.
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return _empty()
    rects = np.array([cv2.boundingRect(c) for c in contours], dtype=np.int64)  # (x, y, w, h)
    shared = _overlapping(rects)
    moments, area = _box_moments(gray, threshold, rects)
    for k in np.flatnonzero(shared):                      # another blob inside the box
        x, y, w, h = (int(v) for v in rects[k])
        own = np.zeros((h, w), np.uint8)
        cv2.drawContours(own, contours, int(k), 255, cv2.FILLED, offset=(-x, -y))
        roi = cv2.bitwise_and(cv2.subtract(gray[y:y + h, x:x + w], threshold), own)
        m = cv2.moments(roi)
        moments[k] = (m["m00"], m["m10"] + x * m["m00"], m["m01"] + y * m["m00"],
                      m["mu20"], m["mu11"], m["mu02"])
        area[k] = cv2.countNonZero(cv2.bitwise_and(mask[y:y + h, x:x + w], own))
    w0 = moments[:, 0]
    keep = (area >= max(1, int(min_area_px))) & (area <= int(max_area_px)) & (w0 > 0)
    moments, area = moments[keep], area[keep]
    w0 = moments[:, 0]
    cuu, cuv, cvv = moments[:, 3] / w0, moments[:, 4] / w0, moments[:, 5] / w0
    # Eigenvalues of [[cuu, cuv], [cuv, cvv]]; a one-pixel blob has none and counts as round.
    half_trace = 0.5 * (cuu + cvv)
    spread = np.sqrt(np.maximum(0.25 * (cuu - cvv) ** 2 + cuv * cuv, 0.0))
    major = half_trace + spread
    minor = np.maximum(half_trace - spread, 0.0)
    roundness = np.where(major > 1e-12, np.sqrt(minor / np.maximum(major, 1e-12)), 1.0)
    ok = roundness >= float(min_roundness)
    centroids = moments[ok, 1:3] / w0[ok, None]
    order = np.lexsort((centroids[:, 0], np.floor(centroids[:, 1])))
    return Blobs(centroids[order], area[ok][order], roundness[ok][order])


def _box_moments(gray: np.ndarray, threshold: int, rects: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per box (x, y, w, h) of ``rects`` (N, 4): the moments (N, 6) of ``value - threshold``
    over its pixels above the threshold, (m00, m10, m01, mu20, mu11, mu02) in image
    coordinates, and (N,) the count of those pixels. All boxes' pixels in one gather (a
    Python loop of ``cv2.moments`` costs more than the arithmetic)."""
    sizes = rects[:, 2] * rects[:, 3]
    blob = np.repeat(np.arange(len(rects)), sizes)
    local = np.arange(len(blob)) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    width = rects[blob, 2]
    du, dv = local % width, local // width
    value = gray[rects[blob, 1] + dv, rects[blob, 0] + du].astype(np.int64) - threshold
    inside = value > 0
    blob, du, dv = blob[inside], du[inside].astype(float), dv[inside].astype(float)
    w = value[inside].astype(float)
    n = len(rects)
    m00 = np.bincount(blob, w, n)
    safe = np.where(m00 > 0, m00, 1.0)
    # Sums about the box's corner (small numbers), then central moments about the centroid.
    cu, cv = np.bincount(blob, w * du, n) / safe, np.bincount(blob, w * dv, n) / safe
    mu20 = np.bincount(blob, w * du * du, n) - m00 * cu * cu
    mu11 = np.bincount(blob, w * du * dv, n) - m00 * cu * cv
    mu02 = np.bincount(blob, w * dv * dv, n) - m00 * cv * cv
    moments = np.stack([m00, m00 * (cu + rects[:, 0]), m00 * (cv + rects[:, 1]),
                        mu20, mu11, mu02], axis=1)
    return moments, np.bincount(blob, minlength=n).astype(np.int64)


def _overlapping(rects: np.ndarray) -> np.ndarray:
    """(N,) bool: the bounding box (x, y, w, h) shares pixels with another box."""
    x0, y0 = rects[:, 0], rects[:, 1]
    x1, y1 = x0 + rects[:, 2], y0 + rects[:, 3]
    hit = ((x0[:, None] < x1[None]) & (x0[None] < x1[:, None]) &
           (y0[:, None] < y1[None]) & (y0[None] < y1[:, None]))
    np.fill_diagonal(hit, False)
    return hit.any(axis=1)


def _empty() -> Blobs:
    return Blobs(np.zeros((0, 2)), np.zeros(0, dtype=np.int64), np.zeros(0))
