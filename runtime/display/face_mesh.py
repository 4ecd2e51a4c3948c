"""The triangulated marker mesh drawn over a point motion (a face): pure functions over arrays,
shared by the matplotlib render (`runtime.display.face_render`) and the viewer
(`runtime.display.face_clip`).

The mesh is the Delaunay triangulation (`scipy.spatial.Delaunay`) of one frame's points
projected onto the image plane of a front view (x right, y up; the face looks along +z,
`runtime.formats.marker_csv`), without triangles whose longest edge exceeds `MAX_EDGE_RATIO`
times the median edge (the slivers along the hull). The same triangles are drawn on every
frame.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay, QhullError

#: Triangles with an edge longer than this times the median edge are dropped.
MAX_EDGE_RATIO = 2.5


def face_mesh(points_xy: np.ndarray) -> np.ndarray:
    """Triangles (F, 3), indices into the points (P, 2) (module docstring). ValueError when
    the points span no triangle (fewer than 3, or all on one line)."""
    points_xy = np.asarray(points_xy, dtype=float)
    try:
        tri = Delaunay(points_xy).simplices
    except (QhullError, ValueError) as exc:
        raise ValueError(f"{len(points_xy)} points span no triangle") from exc
    edges = np.stack([np.linalg.norm(points_xy[tri[:, a]] - points_xy[tri[:, b]], axis=1)
                      for a, b in ((0, 1), (1, 2), (2, 0))], axis=1)
    return tri[edges.max(axis=1) <= MAX_EDGE_RATIO * np.median(edges)]


def mesh_edges(triangles: np.ndarray) -> np.ndarray:
    """(E, 2) int, every edge of the triangles (F, 3) once, its smaller index first, sorted."""
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    pairs = triangles[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2)
    return np.unique(np.sort(pairs, axis=1), axis=0)


def first_complete_frame(points_m: np.ndarray) -> int | None:
    """The first frame of points (T, P, 3) in which every point is finite, or None."""
    complete = np.flatnonzero(np.all(np.isfinite(points_m), axis=(1, 2)))
    return int(complete[0]) if len(complete) else None
