"""The stereo marker path: two cameras' images -> labelled `runtime.types.frames.MarkerFrame`.

Per frame pair (`StereoMarkerPipeline.process`): bright blobs in each view
(`capture.blobs.detect_blobs`), undistortion (`CameraCalibration.undistort`), epipolar
correspondence and triangulation with reprojection-error rejection
(`capture.triangulation.match_and_triangulate`, disambiguated by the labeller's predicted
markers), then labelling to the marker set (`capture.labelling.Labeller`: rest-pose bootstrap,
then tracking). Unlabelled points are ghosts; markers not found are NaN.

The sources that feed it image pairs are `capture.video_pairs` (``stereo:``, two videos or USB
cameras) and `capture.depthai_source` (``depthai:``, ``raw:``); `capture.pair_source` makes
them live sources of marker frames.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from capture.blob_noise import SETTLED_SAMPLES, epipolar_sigma_px, noise_tolerances_px
from capture.gating import prediction_noise_m
from capture.blobs import detect_blobs
from capture.camera_model import CameraCalibration
from capture.assignment import rigid_groups_from_joints
from capture.distance_bounds import distance_bounds_from_joints, marker_distance_bounds
from capture.labelling import Labeller, LabellerSettings
from capture.ray_observation import blob_observations
from capture.rest_pose_fit import rest_pose_markers
from capture.merges import blob_radii_px, merged_pairs
from capture.triangulation import (StereoGeometry, epipolar_distances, match_and_triangulate,
                                   reproject)
from runtime.types.frames import MarkerFrame, MarkerObservations

#: Matched pairs the blob noise is measured from, first in the bootstrap's frames and then as
#: often again until it is settled (`capture.blob_noise`): the dense set gives them in two
#: frames, six markers in about ten.
NOISE_SAMPLES = 60

__all__ = ["StereoSettings", "FrameStats", "StereoMarkerPipeline", "undistorted_blobs",
           "stereo_points"]


@dataclass(frozen=True)
class StereoSettings:
    """threshold : grey level a marker pixel exceeds (0..254)
    min_area_px, max_area_px, min_roundness : blob filters (`detect_blobs`)
    epipolar_tol_px, reprojection_tol_px : correspondence tolerances, undistorted pixels
    min_depth_m : points must lie this far in front of both cameras
    prior_scale_m : distance to the nearest predicted marker worth one epipolar tolerance in
        the correspondence cost (`match_and_triangulate`), with the points' measured noise
        added in quadrature once the bootstrap is over (`capture.gating.prediction_noise_m`)
    labeller : `LabellerSettings`
    """

    threshold: int = 40
    min_area_px: int = 2
    max_area_px: int = 400
    min_roundness: float = 0.8
    epipolar_tol_px: float = 2.0
    reprojection_tol_px: float = 1.5
    min_depth_m: float = 0.2
    prior_scale_m: float = 0.05
    labeller: LabellerSettings = field(default_factory=LabellerSettings)

    def __post_init__(self):
        if not (0 <= self.threshold <= 254 and 1 <= self.min_area_px <= self.max_area_px
                and 0 <= self.min_roundness <= 1 and self.epipolar_tol_px > 0
                and self.reprojection_tol_px > 0 and self.prior_scale_m > 0):
            raise ValueError(f"inconsistent stereo settings: {self}")


class FrameStats(NamedTuple):
    """What one frame pair gave: whether the labeller was bootstrapping (each such frame
    searches the rest pose's heading from scratch, `capture.labelling`), the triangulated
    points (P, 3), the merges (`capture.merges`: (marker whose label was withheld, the marker
    its blob hid) index pairs), each view's blobs (undistorted centroids (N_i, 2) and radii
    (N_i,), pixels), the two blobs each point was triangulated from (P, 2), the point each
    marker was given (M,), -1 for none, the markers (M, 3) predicted for the frame
    (``process``'s ``predicted_world_m``, or None), nanoseconds
    (``time.perf_counter_ns``) spent detecting, matching, labelling and in all, and the
    thread's processor time in all (``time.thread_time_ns``: the wall time less what it spent
    waiting for a core that other processes held). The counts (blobs per view, points,
    labelled markers, ghosts: points left unlabelled) are read from them."""

    bootstrapping: bool
    points_world_m: np.ndarray
    merged: tuple[tuple[int, int], ...]
    blobs_px: tuple[np.ndarray, np.ndarray]
    blob_radii_px: tuple[np.ndarray, np.ndarray]
    blobs_of_point: np.ndarray
    point_of_marker: np.ndarray
    predicted_world_m: np.ndarray | None
    ns_detect: int
    ns_match: int
    ns_label: int
    ns_total: int
    ns_cpu: int

    @property
    def blobs0(self) -> int:
        return len(self.blobs_px[0])

    @property
    def blobs1(self) -> int:
        return len(self.blobs_px[1])

    @property
    def points(self) -> int:
        return len(self.points_world_m)

    @property
    def labelled(self) -> int:
        return int(np.sum(self.point_of_marker >= 0))

    @property
    def ghosts(self) -> int:
        return self.points - self.labelled


class StereoMarkerPipeline:
    """Labelled marker frames from synchronised image pairs of two calibrated cameras.

    cam0, cam1 : `CameraCalibration` of the two views (world -> camera extrinsics)
    marker_names : the marker set's names; frames carry this tuple (one object)
    rest_markers_world_m : (M, 3) the markers in the skeleton's rest pose
        (`capture.rest_pose_fit.rest_pose_markers`), for the bootstrap
    fps : the cameras' frame rate (the labeller uses the frames' timestamps; fps is kept for
        the caller and the source)
    settings : `StereoSettings`
    marker_joints : (M,) the joint each marker rides on, or None; markers sharing a joint
        form the labeller's rigid groups and keep their distances (`capture.labelling`)
    distance_bounds_m : (M, M, 2) the distances the markers keep
        (`capture.distance_bounds.marker_distance_bounds`, which knows the skeleton and so bounds
        markers on neighbouring bones too), or None: those of ``marker_joints`` if given
    The state is the labeller's (one take) and the blob noise measured from its bootstrap on
    (`capture.blob_noise`: ``blob_noise_px``, the epipolar scale, NaN until measured; the
    correspondence tolerances it sets, ``tolerances_px``, never below the settings'); `reset`
    starts a new take. After each `process`, ``last_stats`` holds its `FrameStats`.
    """

    def __init__(self, cam0: CameraCalibration, cam1: CameraCalibration, marker_names,
                 rest_markers_world_m: np.ndarray, fps: float,
                 settings: StereoSettings = StereoSettings(), marker_joints=None,
                 distance_bounds_m: np.ndarray | None = None):
        self.cameras = (cam0, cam1)
        self.labels = tuple(marker_names)
        self.fps = float(fps)
        self.settings = settings
        self.geometry = StereoGeometry.from_cameras(cam0, cam1)
        groups = () if marker_joints is None else rigid_groups_from_joints(marker_joints)
        if distance_bounds_m is None and marker_joints is not None:
            distance_bounds_m = distance_bounds_from_joints(rest_markers_world_m, marker_joints)
        self.labeller = Labeller(self.labels, rest_markers_world_m, settings.labeller, groups,
                                 distance_bounds_m)
        self.reset()

    @classmethod
    def for_marker_set(cls, cam0: CameraCalibration, cam1: CameraCalibration, marker_set,
                       skeleton, fps: float, settings: StereoSettings = StereoSettings()
                       ) -> "StereoMarkerPipeline":
        """The pipeline of ``marker_set`` worn on ``skeleton``: its rest-pose markers for the
        bootstrap, its joints' rigid groups and the distances its markers keep in any pose
        (`capture.distance_bounds.marker_distance_bounds`)."""
        return cls(cam0, cam1, marker_set.names, rest_pose_markers(skeleton, marker_set), fps,
                   settings, marker_set.joints, marker_distance_bounds(skeleton, marker_set))

    def use_marker_set(self, marker_set, skeleton) -> None:
        """Label to ``marker_set`` from the next frame on: the pipeline's markers, their offsets
        measured on the performer (`runtime.cameras.calibrate_markers`), as `for_marker_set` would
        (`Labeller.use_marker_set`). A `ValueError` for other markers."""
        if tuple(marker_set.names) != self.labels:
            raise ValueError("use_marker_set needs the pipeline's own markers, in its order")
        self.labeller.use_marker_set(rest_pose_markers(skeleton, marker_set),
                                     marker_distance_bounds(skeleton, marker_set))

    def reset(self) -> None:
        self.labeller.reset()
        self.last_stats: FrameStats | None = None
        s = self.settings
        self.tolerances_px = (s.epipolar_tol_px, s.reprojection_tol_px)
        self.blob_noise_px = float("nan")
        self._epipolar_px: list[np.ndarray] = []      # `_measure_noise`'s distances
        self._epipolar_cut_px: list[np.ndarray] = []  # and the tolerance each was matched under
        self._noise_count = 0                          # the distances measured from so far

    @property
    def noise_settled(self) -> bool:
        """The blob noise is measured from `capture.blob_noise.SETTLED_SAMPLES` distances and
        measured no more."""
        return self._noise_count >= SETTLED_SAMPLES

    def process(self, image0_u8: np.ndarray, image1_u8: np.ndarray, timestamp_ns: int,
                index: int, predicted_world_m: np.ndarray | None = None) -> MarkerFrame:
        """One frame pair (two (H, W) uint8 images taken at ``timestamp_ns``) -> its
        `MarkerFrame`. ``predicted_world_m`` (M, 3): the solver's predicted markers for this
        frame, NaN where it has none (then the labeller's own prediction is used)."""
        s = self.settings
        cpu0 = time.thread_time_ns()
        t0 = time.perf_counter_ns()
        undistorted, radii = view_blobs(self.cameras, (image0_u8, image1_u8), s)
        t1 = time.perf_counter_ns()
        expected = self.labeller.predict(timestamp_ns, predicted_world_m)
        prior_scale_m = np.hypot(s.prior_scale_m,
                                 prediction_noise_m(self.labeller.noise_covariance_m2))
        matches = match_and_triangulate(self.geometry, undistorted[0], undistorted[1],
                                        *self.tolerances_px, s.min_depth_m, expected,
                                        float(prior_scale_m))
        t2 = time.perf_counter_ns()
        merges = None
        if predicted_world_m is not None:         # where the body says the hidden markers are
            predicted_px = np.stack([reproject(p, predicted_world_m) for p in (
                self.geometry.projection0, self.geometry.projection1)])

            def merges(point_of_marker):
                return merged_pairs(point_of_marker, (matches.index0, matches.index1),
                                    undistorted, radii, predicted_px)

        # this frame's gates, before `label` moves on, for the rays of the markers it leaves
        gates_m = None if predicted_world_m is None else self.labeller.gates()
        result = self.labeller.label(matches.points_world_m, timestamp_ns, predicted_world_m,
                                     merges)
        self._measure_noise(undistorted, matches, result)
        positions = result.positions_world_m
        positions.setflags(write=False)
        observations = None
        if predicted_world_m is not None and not result.bootstrapping:
            observations = self._observations(result.point_of_marker, matches,
                                              predicted_world_m, predicted_px, undistorted,
                                              radii, gates_m)
        frame = MarkerFrame(int(timestamp_ns), int(index), self.labels, positions,
                            observations, self.labeller.label_epoch)
        t3 = time.perf_counter_ns()
        cpu3 = time.thread_time_ns()
        self.last_stats = FrameStats(result.bootstrapping, matches.points_world_m,
                                     result.merged, tuple(undistorted), tuple(radii),
                                     np.stack([matches.index0, matches.index1], axis=1),
                                     result.point_of_marker, predicted_world_m, t1 - t0,
                                     t2 - t1, t3 - t2, t3 - t0, cpu3 - cpu0)
        return frame

    def _observations(self, point_of_marker, matches, predicted_world_m, predicted_px,
                      undistorted, radii, gates_m) -> MarkerObservations | None:
        """The markers left unlabelled, seen along the rays of the blobs certain to be theirs
        (`capture.ray_observation.blob_observations`, within ``gates_m`` (M,) of their body
        predictions; not the blobs a kept label's point was made of), for the live solver;
        None when there are none."""
        of = np.asarray(point_of_marker)
        unseen = np.flatnonzero(of < 0)
        if not len(unseen):
            return None
        claimed = []                  # each view's blobs that a kept label's point was made of
        for view, blob_of_point in enumerate((matches.index0, matches.index1)):
            c = np.zeros(len(undistorted[view]), dtype=bool)
            c[np.asarray(blob_of_point)[of[of >= 0]]] = True
            claimed.append(c)
        points, information = blob_observations(self.cameras, undistorted, radii,
                                                predicted_world_m, predicted_px, unseen,
                                                gates_m, claimed)
        if np.isnan(points[:, 0]).all():
            return None
        return MarkerObservations(points, information)

    def _measure_noise(self, undistorted, matches, result) -> None:
        """Until the blob noise is settled (`capture.blob_noise.SETTLED_SAMPLES` distances):
        keep the epipolar distances of the pairs matched in the bootstrap's frames (the
        performer stands still in the rest pose, so nearly all are right), and after it those
        of the labelled markers' pairs, each with the tolerance it was matched under; measure
        the noise from every `NOISE_SAMPLES` more of them, and when the bootstrap ends, and set
        the tolerances from it. Measured early, so that noisy images still give the bootstrap
        the points it needs; measured on, because the first distances, cut at the settings'
        tolerance, say little of a scale near it."""
        if self.noise_settled:
            return
        pairs = np.arange(len(matches.index0))
        if not result.bootstrapping:
            of = result.point_of_marker
            pairs = of[of >= 0]
        if len(pairs):
            self._epipolar_px.append(np.diag(epipolar_distances(
                self.geometry.fundamental, undistorted[0][matches.index0[pairs]],
                undistorted[1][matches.index1[pairs]])))
            self._epipolar_cut_px.append(np.full(len(pairs), self.tolerances_px[0]))
        count = sum(len(d) for d in self._epipolar_px)
        bootstrap_over = not result.bootstrapping and np.isnan(self.blob_noise_px)
        if count - self._noise_count >= NOISE_SAMPLES or (count and bootstrap_over):
            s = self.settings
            self._noise_count = count
            self.blob_noise_px = epipolar_sigma_px(np.concatenate(self._epipolar_px),
                                                   np.concatenate(self._epipolar_cut_px))
            self.tolerances_px = noise_tolerances_px(self.blob_noise_px, s.epipolar_tol_px,
                                                     s.reprojection_tol_px)


def undistorted_blobs(cameras, images_u8, settings: StereoSettings) -> list[np.ndarray]:
    """Each view's bright blobs (`capture.blobs.detect_blobs`), as undistorted pixel
    centroids (N_i, 2): cameras and images (H, W) uint8 in the same order."""
    return view_blobs(cameras, images_u8, settings)[0]


def view_blobs(cameras, images_u8, settings: StereoSettings
               ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Each view's blobs as `undistorted_blobs`, and their radii (N_i,) in pixels
    (`capture.merges.blob_radii_px`)."""
    s = settings
    out, radii = [], []
    for cam, image in zip(cameras, images_u8):
        blobs = detect_blobs(image, s.threshold, s.min_area_px, s.max_area_px, s.min_roundness)
        out.append(cam.undistort(blobs.centroids_px) if len(blobs.centroids_px)
                   else blobs.centroids_px)
        radii.append(blob_radii_px(blobs.areas_px))
    return out, radii


def stereo_points(cam0: CameraCalibration, cam1: CameraCalibration, image0_u8: np.ndarray,
                  image1_u8: np.ndarray, settings: StereoSettings = StereoSettings()
                  ) -> np.ndarray:
    """The bright points (P, 3) two calibrated views see, unlabelled, in the cameras' world
    frame, metres: the detection and triangulation of `StereoMarkerPipeline` with nothing
    predicted (a fixture such as an L-frame, not a performer)."""
    u0, u1 = undistorted_blobs((cam0, cam1), (image0_u8, image1_u8), settings)
    return match_and_triangulate(StereoGeometry.from_cameras(cam0, cam1), u0, u1,
                                 settings.epipolar_tol_px, settings.reprojection_tol_px,
                                 settings.min_depth_m, None, settings.prior_scale_m
                                 ).points_world_m
