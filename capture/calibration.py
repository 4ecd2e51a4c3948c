"""Camera calibration from ChArUco board views: each camera's intrinsics
(`cv2.calibrateCamera`), then each camera's pose relative to camera 0 (`cv2.stereoCalibrate`
with the intrinsics fixed), with bad views found and left out.

Bad views: a view whose RMS reprojection error exceeds ``max(BAD_FACTOR x median,
BAD_FLOOR_PX)`` (3 x the median, and at least 1 px) is flagged and the fit repeated without
it, until no more views are flagged. A view is a frame index of the (synchronised) videos;
for the stereo fit, a frame both cameras saw the board in, with at least `MIN_COMMON`
corners in common (matched by corner id).

Pure functions over `capture.charuco.BoardView` lists; the videos are read by
`capture.charuco.scan_video`. Not enough usable views is an `InputError` naming ``source``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from capture.camera_model import CameraCalibration
from capture.charuco import MIN_CORNERS, BoardView
from solver.errors import InputError

__all__ = ["ViewFit", "IntrinsicsFit", "StereoFit", "calibrate_intrinsics", "calibrate_stereo",
           "common_views", "flag_bad_views", "camera_from_fits", "MIN_VIEWS", "MIN_COMMON",
           "INTRINSIC_FLAGS", "BAD_FACTOR", "BAD_FLOOR_PX"]

#: Fewest good views a fit needs (a planar target needs several orientations for the lens).
MIN_VIEWS = 6
#: Fewest corners both cameras must see in one frame for it to count as a stereo view.
MIN_COMMON = MIN_CORNERS
#: The lens model fitted: k1, k2, p1, p2 (k3 held at 0: it overfits with few views).
INTRINSIC_FLAGS = cv2.CALIB_FIX_K3
#: A view is bad if its RMS error exceeds max(BAD_FACTOR * median, BAD_FLOOR_PX).
BAD_FACTOR = 3.0
BAD_FLOOR_PX = 1.0
_MAX_ROUNDS = 5
_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-9)


@dataclass(frozen=True, eq=False)
class ViewFit:
    """How a fit explains its views: rms_px, the RMS reprojection error over the good views'
    corners; view_rms_px, {frame: RMS} of every view (the bad ones too, with the final fit);
    bad_frames, the views left out."""

    rms_px: float
    view_rms_px: dict[int, float]
    bad_frames: tuple[int, ...]

    @property
    def good_frames(self) -> tuple[int, ...]:
        return tuple(f for f in self.view_rms_px if f not in self.bad_frames)


@dataclass(frozen=True, eq=False, kw_only=True)
class IntrinsicsFit(ViewFit):
    """One camera's lens and how it fits its views (`ViewFit`): size (width, height) pixels of
    its images; matrix (3, 3) K, pixels; distortions (5,) k1 k2 p1 p2 k3."""

    size: tuple[int, int]
    matrix: np.ndarray
    distortions: np.ndarray


@dataclass(frozen=True, eq=False, kw_only=True)
class StereoFit(ViewFit):
    """Camera 1 relative to camera 0, ``x_cam1 = R @ x_cam0 + T``, and how it fits the frames
    both cameras saw (`ViewFit`, the views' RMS over both cameras' corners): rotation (3,)
    Rodrigues vector of R, translation (3,) T in the board's units (metres)."""

    rotation: np.ndarray
    translation: np.ndarray

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.translation))


def flag_bad_views(rms_px: np.ndarray, factor: float = BAD_FACTOR,
                   floor_px: float = BAD_FLOOR_PX) -> np.ndarray:
    """(V,) bool: views whose RMS error is above ``max(factor * median, floor_px)``."""
    rms = np.asarray(rms_px, dtype=float)
    if rms.size == 0:
        return np.zeros(0, bool)
    return rms > max(factor * float(np.median(rms)), floor_px)


def _rms(residuals: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(np.square(residuals), axis=-1))))


def _pose_residuals(view: BoardView, matrix, distortions) -> np.ndarray:
    """(N, 2) reprojection residuals of the view with its best board pose for this lens."""
    obj, img = view.object_points_m, view.image_points_px
    ok, rvec, tvec = cv2.solvePnP(obj, img, matrix, distortions, flags=cv2.SOLVEPNP_IPPE)
    if ok:
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, matrix, distortions, rvec, tvec)
    if not ok:
        return np.full(img.shape, np.inf)
    projected, _ = cv2.projectPoints(obj, rvec, tvec, matrix, distortions)
    return projected.reshape(-1, 2) - img


def _fit_until_clean(views: Sequence, fit, view_rms, frame_of, source: str, what: str):
    """Fit on all views, flag bad ones, refit without them until nothing changes.
    ``fit(views) -> (result, rms)``; ``view_rms(view, result) -> float``; ``frame_of(view)``
    its frame. Returns (result, the `ViewFit` fields as keywords)."""
    if len(views) < MIN_VIEWS:
        raise InputError(source, f"{what}: the board was found in only {len(views)} frames, "
                                 f"at least {MIN_VIEWS} are needed (show the whole board, "
                                 "tilted different ways, all over the image)")
    bad = np.zeros(len(views), bool)
    for _ in range(_MAX_ROUNDS):
        result, rms = fit([v for v, b in zip(views, bad) if not b])
        errors = np.array([view_rms(v, result) for v in views])
        new_bad = flag_bad_views(errors)
        if np.array_equal(new_bad, bad):
            break
        if np.count_nonzero(~new_bad) < MIN_VIEWS:
            break  # keep the last fit rather than fit on too few views
        bad = new_bad
    return result, {"rms_px": float(rms),
                    "view_rms_px": {frame_of(v): float(e) for v, e in zip(views, errors)},
                    "bad_frames": tuple(frame_of(v) for v, b in zip(views, bad) if b)}


def calibrate_intrinsics(views: Sequence[BoardView], size: tuple[int, int],
                         source: str = "camera", flags: int = INTRINSIC_FLAGS
                         ) -> IntrinsicsFit:
    """A camera's intrinsics from its board views (`cv2.calibrateCamera`), bad views flagged
    and left out. size : (width, height) pixels. `InputError` naming ``source`` for fewer than
    `MIN_VIEWS` views."""
    size = (int(size[0]), int(size[1]))

    def fit(used):
        rms, matrix, distortions, _, _ = cv2.calibrateCamera(
            [v.object_points_m.astype(np.float32) for v in used],
            [v.image_points_px.astype(np.float32) for v in used], size, None, None,
            flags=flags, criteria=_CRITERIA)
        return (matrix, distortions.ravel()), rms

    def view_rms(view, lens):
        return _rms(_pose_residuals(view, *lens))

    (matrix, distortions), quality = _fit_until_clean(
        list(views), fit, view_rms, lambda view: view.frame, source, "intrinsics")
    return IntrinsicsFit(size=size, matrix=matrix, distortions=distortions, **quality)


def common_views(views0: Sequence[BoardView], views1: Sequence[BoardView],
                 min_common: int = MIN_COMMON) -> list[tuple[BoardView, BoardView]]:
    """Pairs of views of the same frame, each cut to the corners both show (same order), for
    frames with at least ``min_common`` common corners."""
    by_frame = {v.frame: v for v in views1}
    pairs = []
    for a in views0:
        b = by_frame.get(a.frame)
        if b is None:
            continue
        shared, ia, ib = np.intersect1d(a.ids, b.ids, assume_unique=True, return_indices=True)
        if len(shared) < min_common:
            continue
        pairs.append((BoardView(a.frame, shared, a.object_points_m[ia], a.image_points_px[ia]),
                      BoardView(b.frame, shared, b.object_points_m[ib], b.image_points_px[ib])))
    return pairs


def calibrate_stereo(views0: Sequence[BoardView], views1: Sequence[BoardView],
                     lens0: IntrinsicsFit, lens1: IntrinsicsFit, source: str = "cameras"
                     ) -> StereoFit:
    """Camera 1's pose relative to camera 0 (`cv2.stereoCalibrate`, intrinsics fixed) from the
    frames both saw the board in; frames either intrinsics fit flagged are not used. Bad
    stereo views are flagged and left out like bad intrinsic views."""
    skip = set(lens0.bad_frames) | set(lens1.bad_frames)
    pairs = [p for p in common_views(views0, views1) if p[0].frame not in skip]

    def fit(used):
        rms, *_, rot, trans, _, _ = cv2.stereoCalibrate(
            [a.object_points_m.astype(np.float32) for a, _ in used],
            [a.image_points_px.astype(np.float32) for a, _ in used],
            [b.image_points_px.astype(np.float32) for _, b in used],
            lens0.matrix, lens0.distortions, lens1.matrix, lens1.distortions, lens0.size,
            flags=cv2.CALIB_FIX_INTRINSIC, criteria=_CRITERIA)
        return (rot, trans.ravel()), rms

    def view_rms(pair, pose):
        return _rms(_stereo_residuals(pair, pose, lens0, lens1))

    (rot, trans), quality = _fit_until_clean(pairs, fit, view_rms, lambda pair: pair[0].frame,
                                             source, "stereo (frames both cameras see)")
    return StereoFit(rotation=cv2.Rodrigues(rot)[0].ravel(), translation=trans, **quality)


def _stereo_residuals(pair, pose, lens0: IntrinsicsFit, lens1: IntrinsicsFit) -> np.ndarray:
    """(2N, 2) residuals of a frame in both cameras with the relative pose fixed: the board
    pose is fitted to camera 0, then refined over both cameras."""
    a, b = pair
    rot, trans = pose
    obj = a.object_points_m
    ok, rvec, tvec = cv2.solvePnP(obj, a.image_points_px, lens0.matrix, lens0.distortions,
                                  flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return np.full((2 * len(obj), 2), np.inf)
    def residuals(x):
        rot0 = cv2.Rodrigues(x[:3])[0]
        rot1, t1 = rot @ rot0, rot @ x[3:] + trans  # camera 1 from the board via camera 0
        p0, _ = cv2.projectPoints(obj, x[:3], x[3:], lens0.matrix, lens0.distortions)
        p1, _ = cv2.projectPoints(obj, cv2.Rodrigues(rot1)[0], t1, lens1.matrix,
                                  lens1.distortions)
        return np.concatenate([p0.reshape(-1, 2) - a.image_points_px,
                               p1.reshape(-1, 2) - b.image_points_px])

    x0 = np.concatenate([rvec.ravel(), tvec.ravel()])
    flat = least_squares(lambda x: residuals(x).ravel(), x0, method="lm").x
    return residuals(flat)


def camera_from_fits(name: str, lens: IntrinsicsFit, stereo: StereoFit | None = None
                     ) -> CameraCalibration:
    """A `CameraCalibration` in camera 0's frame: camera 0 itself (``stereo`` None) at the
    origin, looking along +z, or the camera the stereo fit placed."""
    if stereo is None:
        rotation, translation = np.zeros(3), np.zeros(3)
    else:
        rotation, translation = stereo.rotation, stereo.translation
    return CameraCalibration(name, lens.size, lens.matrix, lens.distortions, rotation,
                             translation)
