"""A point motion (a face) made ready to draw: what `pantomap view FACE.c3d` plays.

A point motion is a C3D (``POINT:UNITS`` honoured, the up axis from the file or ``up``) or a
marker CSV (`runtime.formats.marker_csv`) of labelled points: the output of ``pantomap solve
--model face.npz``, or a capture such as an AnimFace take. `read_point_motion` reads and checks
it (every problem one `solver.errors.InputError` naming the file); `load_face_clip` adds the
triangulated marker mesh (`runtime.display.face_mesh`) of its first frame in which every point is
seen.

A `FaceClip` has the interface `runtime.display.view` plays (``num_frames``, ``fps``, ``state``,
``camera``), as `runtime.display.clip.BodyClip` has for bodies: each frame is a
`viewer.scene.FrameState` of the mesh (``mesh_points_m``, ``mesh_edges``) and the points as markers
(the ``markers`` layer). It has no skeleton, so follow mode and the trail do nothing."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime.display.face_mesh import face_mesh, first_complete_frame, mesh_edges
from runtime.types.markers import MarkerTrack
from runtime.offline.point_training import read_point_file
from solver.errors import InputError
from viewer.camera import OrbitCamera, frame_box
from viewer.controls import MIN_DISTANCE_M
from viewer.scene import FrameState

#: File types that hold a point motion.
POINT_MOTION_SUFFIXES = (".c3d", ".csv")
#: The face camera: in front of the face (on its +z side, where it looks), 10 degrees up.
FACE_CAMERA_YAW_DEG = 0.0
FACE_CAMERA_PITCH_DEG = 10.0
#: Fewest points a mesh is made of.
MIN_POINTS = 3


def is_point_motion(path: str | Path) -> bool:
    """True when ``path`` names a point motion file by its type (`POINT_MOTION_SUFFIXES`)."""
    return Path(path).suffix.lower() in POINT_MOTION_SUFFIXES


def read_point_motion(path: str | Path, up: str | None = None) -> MarkerTrack:
    """The points of a point motion file (world frame, metres, NaN where unseen); InputError
    for a file of another kind, one that cannot be read, or one of fewer than `MIN_POINTS`
    points."""
    path = Path(path)
    if not is_point_motion(path):
        kind = ("a body motion (BVH), not point data" if path.suffix.lower() == ".bvh"
                else f"not a point motion file ({path.suffix or 'no extension'})")
        raise InputError(path, f"is {kind}: expected a C3D (or marker CSV) of points, such "
                         "as the output of pantomap solve --model face.npz")
    track = read_point_file(path, up)
    if track.num_markers < MIN_POINTS:
        raise InputError(path, f"has {track.num_markers} point(s): a face mesh needs at "
                         f"least {MIN_POINTS}")
    return track


def mesh_triangles(track: MarkerTrack) -> np.ndarray:
    """(F, 3) the mesh (`runtime.display.face_mesh.face_mesh`) of the track's first frame in which
    every point is seen, in the front view's image plane; InputError when there is none."""
    points = track.positions_world_m
    first = first_complete_frame(points)
    if first is None:
        raise InputError(track.source, "no frame has every point: cannot build the mesh")
    try:
        return face_mesh(points[first, :, :2])
    except ValueError as exc:
        raise InputError(track.source, f"frame {first}: {exc}, no mesh") from None


def face_camera(points_m: np.ndarray, aspect: float) -> OrbitCamera:
    """A front camera (`FACE_CAMERA_YAW_DEG`, `FACE_CAMERA_PITCH_DEG`) seeing every finite
    point (..., 3) of the motion, no nearer than the viewer's closest zoom
    (`viewer.controls.MIN_DISTANCE_M`), for an image of width / height ``aspect``."""
    cloud = np.asarray(points_m, dtype=float).reshape(-1, 3)
    cloud = cloud[np.all(np.isfinite(cloud), axis=1)]
    return frame_box(cloud.min(axis=0), cloud.max(axis=0), aspect, FACE_CAMERA_YAW_DEG,
                     FACE_CAMERA_PITCH_DEG, min_distance_m=MIN_DISTANCE_M)


@dataclass(frozen=True, eq=False)
class FaceClip:
    """A point motion of T frames and its mesh, world frame (Y up), metres.

    points_m : (T, P, 3) NaN where a point is not seen; edges : (E, 2) the mesh's edges,
    indices into the points; fps : frames per second
    """

    points_m: np.ndarray
    edges: np.ndarray
    fps: float

    @property
    def num_frames(self) -> int:
        return len(self.points_m)

    def state(self, i: int, trail_start: int = 0, hud: tuple[str, ...] = ()) -> FrameState:
        """Frame ``i``: the mesh and the points (``trail_start`` is unused: no root)."""
        points = self.points_m[i]
        return FrameState(mesh_points_m=points, mesh_edges=self.edges,
                          markers_solved_m=points, hud=hud)

    def camera(self, aspect: float) -> OrbitCamera:
        """`face_camera` of every frame, for an image of width / height ``aspect``."""
        return face_camera(self.points_m, aspect)


def load_face_clip(path: str | Path, up: str | None = None) -> FaceClip:
    """Read a point motion and build its mesh (module docstring); InputError for bad
    input."""
    track = read_point_motion(path, up)
    return FaceClip(track.positions_world_m, mesh_edges(mesh_triangles(track)), track.fps)
