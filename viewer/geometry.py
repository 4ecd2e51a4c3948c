"""Mesh builders and bone placement: pure functions over arrays, no GPU.

Meshes are triangle lists (every three rows one triangle, counter-clockwise seen from
outside). The capsule is drawn by instancing one mesh with a per-bone start, rotation, length
and radius, so its rows hold the vertex in two parts the vertex shader scales separately::

    local = radius * row[:3] + length * row[3] * (0, 1, 0)

``row[:3]`` is a point of the unit sphere (and so also the vertex normal) and ``row[3]`` is 1
on the upper hemisphere (the far end of the bone) and 0 on the lower one: the caps stay round
whatever the length, and a length of 0 is a sphere of the given radius.
"""

from __future__ import annotations

import numpy as np

#: Default tessellation: segments around the axis and rings from pole to pole (even).
SEGMENTS = 16
RINGS = 10


def _latitude_grid(latitudes_rad: np.ndarray, along: np.ndarray, segments: int) -> np.ndarray:
    """Triangle list over rows of constant latitude (north pole first, south pole last).

    latitudes_rad : (R,) from +pi/2 down to -pi/2; along : (R,) the ``row[3]`` of each row
    Returns (3 * triangles, 4) rows ``(x, y, z, along)``; the one-point pole rows get one
    triangle per segment instead of two.
    """
    lat, lon = np.meshgrid(latitudes_rad, np.linspace(0.0, 2.0 * np.pi, segments + 1),
                           indexing="ij")
    grid = np.stack([np.cos(lat) * np.cos(lon), np.sin(lat), -np.cos(lat) * np.sin(lon),
                     np.broadcast_to(np.asarray(along, float)[:, None], lat.shape)], axis=-1)
    north, south = np.isclose(latitudes_rad, np.pi / 2), np.isclose(latitudes_rad, -np.pi / 2)
    triangles = []
    for i in range(len(latitudes_rad) - 1):
        for j in range(segments):
            a, b, c, d = grid[i, j], grid[i + 1, j], grid[i + 1, j + 1], grid[i, j + 1]
            if not south[i + 1]:
                triangles.append((a, b, c))
            if not north[i]:
                triangles.append((a, c, d))
    return np.asarray(triangles, dtype=np.float32).reshape(-1, 4)


def sphere(segments: int = SEGMENTS, rings: int = RINGS) -> np.ndarray:
    """Unit sphere at the origin, (3 * triangles, 3); each row is also its vertex normal."""
    latitudes = np.linspace(np.pi / 2, -np.pi / 2, rings + 1)
    return _latitude_grid(latitudes, np.zeros(rings + 1), segments)[:, :3]


def capsule(segments: int = SEGMENTS, rings: int = RINGS) -> np.ndarray:
    """Capsule along +Y from the origin, (3 * triangles, 4) rows ``(x, y, z, along)`` as the
    module docstring describes: two hemispheres of the unit sphere joined by a cylinder band
    (the equator ring appears twice, with along 0 and 1). ``rings`` must be even."""
    if rings % 2:
        raise ValueError(f"rings must be even to split the sphere at its equator, got {rings}")
    half = np.linspace(np.pi / 2, 0.0, rings // 2 + 1)
    latitudes = np.concatenate([half, -half[::-1]])
    along = np.repeat([1.0, 0.0], rings // 2 + 1)
    return _latitude_grid(latitudes, along, segments)


def grid_lines(half_extent_m: float, spacing_m: float = 1.0) -> np.ndarray:
    """Line segments of a square grid on the ground (Y = 0) centred on the origin.

    Lines every ``spacing_m`` in X and in Z out to ``+-half_extent_m`` (rounded down to whole
    spacings). Returns (2 * L, 3) endpoints, every two rows one segment, metres.
    """
    n = int(np.floor(half_extent_m / spacing_m + 1e-9))
    ticks = np.arange(-n, n + 1) * spacing_m
    edge = n * spacing_m
    zeros = np.zeros_like(ticks)
    along_z = np.stack([np.stack([ticks, zeros, -edge + zeros], 1),
                        np.stack([ticks, zeros, edge + zeros], 1)], axis=1)   # x = const
    along_x = along_z[..., ::-1]                                               # z = const
    return np.concatenate([along_z, along_x]).reshape(-1, 3).astype(np.float32)


def bone_frames(start_m: np.ndarray, end_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Place a primitive built along +Y (from the origin, unit length) between two points.

    start_m, end_m : (N, 3) the bone's ends, metres
    Returns rot (N, 3, 3), a rotation whose second column (the image of +Y) is the unit
    direction from start to end (the identity where the bone has zero length), and length
    (N,) metres. A primitive vertex ``v`` goes to ``start + rot @ (v * [1, length, 1])``; the
    primitives here are symmetric about their axis, so the spin about it is arbitrary.
    """
    delta = np.asarray(end_m, dtype=float) - np.asarray(start_m, dtype=float)
    length = np.linalg.norm(delta, axis=-1)
    y = np.where(length[:, None] > 1e-9, delta / np.maximum(length, 1e-300)[:, None],
                 [0.0, 1.0, 0.0])
    # Any helper axis not parallel to the bone gives a perpendicular x.
    helper = np.where(np.abs(y[:, :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    x = helper - np.sum(helper * y, axis=-1, keepdims=True) * y
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1), length


def floor_discs(centres_m, radius_m: float, segments: int = 24) -> np.ndarray:
    """Flat discs lying in horizontal planes (normal +Y), one per centre.

    centres_m : (C, 3) metres; radius_m : every disc's radius
    Returns (3 * segments * C, 3) triangle-list vertices, metres: a fan of ``segments``
    triangles round each centre, counter-clockwise seen from above.
    """
    centres = np.asarray(centres_m, dtype=float).reshape(-1, 3)
    angles = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    # Counter-clockwise seen from +Y: x = cos, z = -sin (as in `_latitude_grid`).
    rim = radius_m * np.stack([np.cos(angles), np.zeros_like(angles), -np.sin(angles)], 1)
    fan = np.stack([np.zeros((segments, 3)), rim[:-1], rim[1:]], axis=1)   # (S, 3, 3)
    return (centres[:, None, None, :] + fan[None]).reshape(-1, 3).astype(np.float32)


def polyline_segments(polylines) -> np.ndarray:
    """Line segments of polylines: each (K, 3) polyline joins its consecutive points; a
    segment with a NaN end is left out, so NaN rows break a line into pieces.

    Returns (2 * S, 3) endpoints, every two rows one segment.
    """
    pieces = [np.zeros((0, 2, 3))]
    for line in polylines:
        points = np.asarray(line, dtype=float).reshape(-1, 3)
        pieces.append(_finite_pairs(np.stack([points[:-1], points[1:]], axis=1)))
    return np.concatenate(pieces).reshape(-1, 3)


def mesh_segments(points_m: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Line segments of a mesh's edges: points (P, 3) metres, edges (E, 2) indices into
    them; an edge with a NaN end is left out. Returns (2 * S, 3) endpoints, every two rows
    one segment."""
    pairs = np.asarray(points_m, dtype=float)[np.asarray(edges, dtype=np.int64).reshape(-1, 2)]
    return _finite_pairs(pairs).reshape(-1, 3)


def _finite_pairs(pairs: np.ndarray) -> np.ndarray:
    """The segments (S, 2, 3) whose both ends are finite."""
    return pairs[np.all(np.isfinite(pairs), axis=(1, 2))]
