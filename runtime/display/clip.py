"""A motion file made ready to draw: the shared input of `pantomap render` and `pantomap view`.

`load_clip` reads a BVH motion and, optionally, what is drawn with it, all validated here at
the edge (every problem one `solver.errors.InputError` naming the file):

- ``markers_c3d``: a C3D file's markers, drawn as observed markers, paired with the motion by
  time (the nearest marker sample to each frame's time; none where the file has none);
- ``markerset``: a marker set (TOML) on the motion's skeleton, whose markers, carried by the
  motion, are drawn as solved markers; with a C3D too, the C3D's markers are matched to the
  set's by label and a residual line joins each observed marker to its solved one;
- ``constraints``: a constraint file (`runtime.offline.constraint_file`) for a motion of the BVH's
  skeleton, frame count and rate (the output of ``pantomap solve``, say): its key frames are
  drawn as ghosts, its multi-frame position targets as trajectory paths, and each contact as a
  disc on the floor while it holds. A contact's disc lies under the mean position, over the
  contact's frames, of its body point in the motion shown, at the contact's ground height
  (world Y = 0 when the file gives none).

A `BodyClip` turns a frame number into a `viewer.scene.FrameState`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime.offline.constraint_file import load_constraints
from runtime.formats.bvh import load_bvh_motion
from runtime.formats.c3d import read_c3d
from runtime.types.marker_set import load_marker_set
from runtime.types.markers import MarkerTrack
from solver.constraints import ConstraintSet
from solver.errors import InputError
from solver.kinematics import forward_kinematics, points_world
from solver.skeleton import Motion, Skeleton
from viewer.body import point_tree_parents, pose_points
from viewer.camera import OrbitCamera, frame_box
from viewer.scene import FrameState

#: Where the auto camera stands: 60 degrees round from the world's +Z (the CMU walking
#: direction) towards +X, 15 degrees up.
CAMERA_YAW_DEG = 60.0
CAMERA_PITCH_DEG = 15.0


def skeleton_points(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions and the end sites (bone tips) as one point tree.

    Returns points (T, J + E, 3) metres, the J joints then the E end sites, and parents
    (J + E,): an end site's parent is the joint it ends.
    """
    skeleton = motion.skeleton
    points = pose_points(skeleton.parents, skeleton.end_sites_m, motion.rot_local,
                         motion.pos_local_m)
    return points, point_tree_parents(skeleton.parents, skeleton.end_sites_m)


def markers_at_times(track: MarkerTrack, times_s: np.ndarray) -> np.ndarray:
    """(T, M, 3) the marker sample nearest each time (seconds from the track's first
    sample); NaN where the time is more than half a sample outside the track."""
    index = np.rint(np.asarray(times_s) * track.fps).astype(np.int64)
    inside = (index >= 0) & (index < track.num_frames)
    out = np.full((len(index), track.num_markers, 3), np.nan)
    out[inside] = track.positions_world_m[index[inside]]
    return out


def markers_by_label(track: MarkerTrack, names: tuple[str, ...]) -> MarkerTrack:
    """The track with one column per name, in that order, NaN for a name the track lacks;
    InputError when it has none of them."""
    if not set(names) & set(track.labels):
        raise InputError(track.source, f"none of the marker set's {len(names)} markers is in "
                         f"this file; it has: {', '.join(track.labels[:8])}"
                         f"{' ...' if len(track.labels) > 8 else ''}")
    out = np.full((track.num_frames, len(names), 3), np.nan)
    for j, name in enumerate(names):
        if name in track.labels:
            out[:, j] = track.positions_world_m[:, track.index(name)]
    return MarkerTrack(names, out, track.fps, track.source)


def auto_camera(points_m: np.ndarray, markers_m: np.ndarray | None, aspect: float
                ) -> OrbitCamera:
    """A camera seeing every point (..., 3) and finite marker (..., 3) of the motion and
    the floor under them, from (`CAMERA_YAW_DEG`, `CAMERA_PITCH_DEG`)."""
    cloud = np.asarray(points_m, dtype=float).reshape(-1, 3)
    if markers_m is not None:
        cloud = np.concatenate([cloud, np.asarray(markers_m, dtype=float).reshape(-1, 3)])
    cloud = cloud[np.all(np.isfinite(cloud), axis=1)]
    lo, hi = cloud.min(axis=0), cloud.max(axis=0)
    lo[1], hi[1] = min(lo[1], 0.0), max(hi[1], 0.0)
    return frame_box(lo, hi, aspect, CAMERA_YAW_DEG, CAMERA_PITCH_DEG)


def keyframe_ghosts(constraints: ConstraintSet, skeleton: Skeleton) -> np.ndarray:
    """(K, J + E, 3) the point tree (`skeleton_points`) of each key pose, metres."""
    keys = constraints.keyframes
    if keys is None:
        return np.zeros((0, len(point_tree_parents(skeleton.parents, skeleton.end_sites_m)),
                         3))
    pos_local = np.repeat(skeleton.offsets_m[None], len(keys.frames), axis=0)
    pos_local[:, 0] = keys.root_pos_world_m
    return pose_points(skeleton.parents, skeleton.end_sites_m, keys.rot_local, pos_local)


def trajectory_paths(constraints: ConstraintSet) -> tuple[np.ndarray, ...]:
    """One polyline (N, 3) per position constraint of two or more frames: its targets in
    frame order (NaN where a frame has none)."""
    paths = []
    for position in constraints.positions:
        if len(position.frames) >= 2:
            paths.append(position.targets_world_m[np.argsort(position.frames, kind="stable")])
    return tuple(paths)


def contact_discs(constraints: ConstraintSet, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """spans (C, 2) int, each contact's first and last frame, and points (C, 3) metres, where
    its disc lies (module docstring)."""
    contacts = constraints.contacts
    spans = np.array([[c.start, c.end] for c in contacts], dtype=np.int64).reshape(-1, 2)
    points = np.zeros((len(contacts), 3))
    if contacts:
        rot_world, pos_world = forward_kinematics(motion.skeleton.parents, motion.rot_local,
                                                  motion.pos_local_m)
    for k, c in enumerate(contacts):
        frames = slice(c.start, c.end + 1)
        body = points_world(rot_world[frames], pos_world[frames], [c.joint], [c.offset_m])
        points[k] = body[:, 0].mean(axis=0)
        points[k, 1] = 0.0 if c.ground_height_m is None else c.ground_height_m
    return spans, points


@dataclass(frozen=True, eq=False)
class BodyClip:
    """A motion of T frames and what is drawn with it, world frame (Y up), metres.

    points_m : (T, P, 3) the point tree of every frame (`skeleton_points`); parents : (P,)
    fps : frames per second
    markers_observed_m, markers_solved_m : (T, M, 3) each, or None; NaN where not seen
    ghosts_m : (G, P, 3) key-frame poses; paths_m : polylines (N_i, 3) of trajectory targets
    contact_spans : (C, 2) int, first and last frame of each contact; contact_points_m (C, 3)
    """

    points_m: np.ndarray
    parents: np.ndarray
    fps: float
    markers_observed_m: np.ndarray | None = None
    markers_solved_m: np.ndarray | None = None
    ghosts_m: np.ndarray | None = None
    paths_m: tuple[np.ndarray, ...] = ()
    contact_spans: np.ndarray | None = None
    contact_points_m: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return len(self.points_m)

    def times_s(self) -> np.ndarray:
        return np.arange(self.num_frames) / self.fps

    def state(self, i: int, trail_start: int = 0, hud: tuple[str, ...] = ()) -> FrameState:
        """Frame ``i``: the body, its markers, the root's trail from frame ``trail_start``,
        every ghost and path, and the contacts that hold at ``i``."""
        active = np.zeros(0, dtype=bool)
        if self.contact_spans is not None:
            active = (self.contact_spans[:, 0] <= i) & (i <= self.contact_spans[:, 1])
        return FrameState(
            self.points_m[i], self.parents,
            markers_observed_m=None if self.markers_observed_m is None
            else self.markers_observed_m[i],
            markers_solved_m=None if self.markers_solved_m is None
            else self.markers_solved_m[i],
            trail_m=self.points_m[trail_start:i + 1, 0], hud=hud, ghosts_m=self.ghosts_m,
            paths_m=self.paths_m,
            contacts_m=None if self.contact_points_m is None
            else self.contact_points_m[active])

    def camera(self, aspect: float) -> OrbitCamera:
        """`auto_camera` of everything the clip draws, for an image of width / height
        ``aspect``."""
        extra = [np.zeros((0, 3))]
        for points in (self.markers_observed_m, self.markers_solved_m, self.ghosts_m,
                       self.contact_points_m, *self.paths_m):
            if points is not None:
                extra.append(np.reshape(points, (-1, 3)))
        return auto_camera(self.points_m, np.concatenate(extra), aspect)


def load_clip(bvh_path, markers_c3d=None, markerset=None, constraints=None,
              up: str | None = None) -> BodyClip:
    """Read a BVH and what is drawn with it (module docstring); ``up`` is the C3D's up axis
    where the file does not say. Raises InputError for any bad input."""
    motion, _, _ = load_bvh_motion(bvh_path)
    skeleton = motion.skeleton
    points, parents = skeleton_points(motion)
    times = np.arange(motion.num_frames) / motion.fps
    marker_set = None if markerset is None else load_marker_set(markerset, skeleton)
    observed = solved = None
    if markers_c3d is not None:
        track = read_c3d(markers_c3d, up)[0]
        if marker_set is not None:
            track = markers_by_label(track, marker_set.names)
        observed = markers_at_times(track, times)
    if marker_set is not None:
        rot_world, pos_world = forward_kinematics(skeleton.parents, motion.rot_local,
                                                  motion.pos_local_m)
        solved = points_world(rot_world, pos_world, marker_set.joints, marker_set.offsets_m)
    if constraints is None:
        return BodyClip(points, parents, motion.fps, observed, solved)
    cs = load_constraints(constraints, skeleton)
    if cs.num_frames > motion.num_frames or not np.isclose(cs.fps, motion.fps, rtol=1e-3):
        raise InputError(constraints, f"is for {cs.num_frames} frames at {cs.fps:g} fps, but "
                         f"{Path(bvh_path).name} has {motion.num_frames} frames at "
                         f"{motion.fps:g} fps; show it with the motion solved from it")
    spans, discs = contact_discs(cs, motion)
    return BodyClip(points, parents, motion.fps, observed, solved, keyframe_ghosts(cs, skeleton),
                trajectory_paths(cs), spans, discs)
