"""The constraint file for a point model (facial animation, paper §6.2): the same TOML as for a
body, with points named where a body names joints. The top level, the likelihood scales
(``[sigmas]``, ``sigma``), frame selection, ``[cameras.NAME]``, ``[[projection]]`` and
``[[contact]]`` are common to both (`runtime.offline.constraint_parser`), and so are the messages
and the file paths (`runtime.offline.constraint_file`).

Default scales are `solver.constraints.DEFAULT_POINT_SIGMAS` (a face moves millimetres: 0.1 mm
for points, 0.1 px for projections).

Coordinates are the model's head frame (metres, Y up), the frame every training frame was
rigidly aligned to (`solver.rigid`). Points read from a C3D or CSV file are first aligned the
same way, frame by frame, on the model's alignment markers (which the file must hold): head
motion in the file does not reach the constraints.

``[keyframes]`` -- every point at some frames, from frames of a C3D or CSV::

    csv = "take.csv"             # or c3d = "take.c3d" (with up = "y"|"z" if it does not say)
    frames = [0, 30, 60]         # motion frames (distinct)
    source_frames = [0, 45, 90]  # optional: the file frames (0-based, at the file's own rate);
                                 # default 0 .. len(frames)-1
    sigma = 1e-4                 # optional, metres (or weight = 1 / sigma^2)

The file must hold every model point, seen at every source frame.

``[[position]]`` -- a point at target positions::

    point = "Mouth_Lend"
    frame = 40                    # with any frame selection:
    target = [0.03, -0.05, 0.1]   #   one target (metres, head frame) for every selected frame,
    targets = [[x, y, z], ...]    #   one per frame, or, for start .. end, a file's track:
    csv = "take.csv"              #   a marker CSV or c3d = "take.c3d" (up = ... as above),
    marker = "Mouth_Lend"         #   optional: its label there (default: point)
    source_start = 0              #   optional: the file frame aligned with start
    robust = false                # optional
    sigma = 1e-4                  # optional, metres (or weight = 1 / sigma^2)

``[[distance]]`` -- the distance between two points::

    a = "Mouth_Lend"
    b = "Mouth_Rend"
    frames = [10, 20]             # or frame / start + end
    distance = 0.05               # metres at every selected frame, or distances = [...], or,
    csv = "take.csv"              #   for start .. end, as measured in a file (c3d = ... too;
    source_start = 0              #   no alignment needed: distances are rigid-invariant)

``[[projection]]`` -- a point's pixel position under a ``[cameras.NAME]`` camera (whose
world is the head frame)::

    point = "NoseHead"
    camera = "front"
    frames = [0, 30]
    pixels = [[u, v], [u, v]]     # or pixel = [u, v]

``[[contact]]`` -- a point stays put from ``start`` to ``end``: ``point``, ``start``, ``end``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from runtime.offline.constraint_parser import FRAME_SELECT, SCALE_KEYS, ConstraintParser
from runtime.offline.constraint_sources import short_list
from runtime.formats.c3d import read_c3d
from runtime.formats.marker_csv import read_marker_csv
from runtime.types.toml_table import TomlTable, decode_toml, describe, read_toml_text
from solver.constraints import DEFAULT_POINT_WEIGHTS, ConstraintSet, Distance, PointKeyFrames
from solver.point_layout import PointLayout
from solver.rigid import head_from_world

_FILE = ("c3d", "csv", "up", "source_start")
_KEYFRAME_KEYS = ("c3d", "csv", "up", "frames", "source_frames") + SCALE_KEYS
_POSITION_KEYS = FRAME_SELECT + _FILE + ("point", "target", "targets", "marker", "robust"
                                         ) + SCALE_KEYS
_DISTANCE_KEYS = FRAME_SELECT + _FILE + ("a", "b", "distance", "distances") + SCALE_KEYS
_PROJECTION_KEYS = FRAME_SELECT + ("point", "camera", "pixel", "pixels") + SCALE_KEYS
_CONTACT_KEYS = ("point", "start", "end", "ground") + SCALE_KEYS


def load_point_constraints(path, layout: PointLayout) -> ConstraintSet:
    """Read and validate a point constraint file (module docstring); InputError naming the
    file for any problem."""
    text = read_toml_text(path, "constraint file")
    return parse_point_constraints(text, layout, Path(os.path.abspath(path)).parent, str(path))


def parse_point_constraints(text: str, layout: PointLayout, base_dir: Path, source: str
                            ) -> ConstraintSet:
    doc = decode_toml(text, str(source))
    return PointConstraintParser(doc, layout, Path(base_dir), str(source)).run()


class PointConstraintParser(ConstraintParser):
    """A constraint file on a point model: points by name (no offsets), key frames and tracks
    from point files aligned to the head frame."""

    NAME_KEY = "point"
    TABLES = {"keyframes": _KEYFRAME_KEYS, "position": _POSITION_KEYS,
              "distance": _DISTANCE_KEYS, "projection": _PROJECTION_KEYS,
              "contact": _CONTACT_KEYS}

    def __init__(self, doc: dict, layout: PointLayout, base_dir: Path, source: str):
        super().__init__(doc, base_dir, source, DEFAULT_POINT_WEIGHTS)
        self.layout = layout
        self._aligned: dict[tuple, tuple] = {}

    def index(self, name: str) -> int:
        return self.layout.index(name)

    def _file_kind(self, t: TomlTable) -> str | None:
        kinds = [k for k in ("c3d", "csv") if t.has(k)]
        if len(kinds) > 1:
            raise t.error("give one of c3d or csv, not both")
        if t.has("up") and kinds != ["c3d"]:
            raise t.error("up applies to c3d only")
        return kinds[0] if kinds else None

    def _point_track(self, t: TomlTable, kind: str, align: bool = True):
        """(positions (T, M, 3) -- head frame when ``align`` --, labels, fps, written)."""
        path, written = self._path(t, kind)
        up = None
        if t.has("up"):
            up = t.string("up").lower()
            if up not in ("y", "z"):
                raise t.error(f"up must be \"y\" or \"z\", got {describe(t['up'])}")
        key = (kind, str(path), up, align)
        if key not in self._aligned:
            read = (lambda: read_c3d(path, up)[0]) if kind == "c3d" else (
                lambda: read_marker_csv(path))
            track = self._read(t, kind, written, path, read)
            positions = track.positions_world_m
            if align:
                subset = [self.layout.names[i] for i in self.layout.alignment]
                missing = [n for n in subset if n not in track.labels]
                if missing:
                    raise t.error(f"{kind} {written!r} lacks the alignment markers "
                                  f"{short_list(missing)} (needed to remove head motion)")
                cols = [track.labels.index(n) for n in subset]
                _, rot, trans = head_from_world(positions[:, cols],
                                                self.layout.neutral_head_m[self.layout.alignment],
                                                np.arange(len(cols)))
                positions = np.einsum("tba,tpb->tpa", rot, positions - trans[:, None, :])
            self._aligned[key] = (positions, track.labels, track.fps)
        positions, labels, fps = self._aligned[key]
        return positions, labels, fps, written

    def _marker_points(self, t: TomlTable, kind: str, source_start: int, count: int
                       ) -> np.ndarray:
        positions, labels, fps, written = self._point_track(t, kind)
        label = t.string("marker") if t.has("marker") else t.string("point")
        if label not in labels:
            raise t.error(f"{kind} {written!r} has no marker {label!r}; it has: "
                          f"{short_list(labels, 40)}")
        return self._track_span(t, positions[:, labels.index(label)], fps,
                                f"{kind} {written!r} marker {label!r}", source_start, count)

    def _keyframes(self, t: TomlTable) -> PointKeyFrames:
        t.require("frames", "the motion frames of the key frames")
        frames = self._frame_list(t, "frames")
        kind = self._file_kind(t)
        if kind is None:
            raise t.error("give the file the key frames come from: csv = ... or c3d = ...")
        positions, labels, _, written = self._point_track(t, kind)
        missing = [n for n in self.layout.names if n not in labels]
        if missing:
            raise t.error(f"{kind} {written!r} lacks the model points {short_list(missing)}")
        cols = [labels.index(n) for n in self.layout.names]
        src = self._source_frames(t, len(frames), len(positions), written)
        points = positions[src][:, cols]
        bad = np.flatnonzero(~np.all(np.isfinite(points), axis=(1, 2)))
        if len(bad):
            raise t.error(f"{kind} {written!r}: source frame {int(src[bad[0]])} has missing "
                          "markers (a key frame needs every point)")
        return PointKeyFrames(frames=frames, points_head_m=np.array(points),
                              weight=self._weight(t, "keyframe"))

    def _distance(self, t: TomlTable) -> Distance:
        a = self._joint(t, "a")
        b = self._joint(t, "b")
        kind = self._file_kind(t)
        forms = [k for k in ("distance", "distances") if t.has(k)] + ([kind] if kind else [])
        if len(forms) != 1:
            raise t.error("give exactly one of distance (metres), distances (one per frame), "
                          "csv or c3d")
        if kind is None:
            if t.has("source_start"):
                raise t.error("source_start applies to csv or c3d only")
            frames = self._select_frames(t)
            distances = self._distance_values(t, forms[0], frames)
            return Distance(joint_a=a, offset_a_m=np.zeros(3), joint_b=b,
                            offset_b_m=np.zeros(3), frames=frames, distances_m=distances,
                            weight=self._weight(t, "distance"))
        if t.has("frame") or t.has("frames"):
            raise t.error(f"a {kind} track covers a range of frames: give start and end")
        start, end = self._range(t)
        count = end - start + 1
        positions, labels, fps, written = self._point_track(t, kind, align=False)
        tracks = []
        for name in (t.string("a"), t.string("b")):
            if name not in labels:
                raise t.error(f"{kind} {written!r} has no marker {name!r}")
            tracks.append(self._track_span(t, positions[:, labels.index(name)], fps,
                                           f"{kind} {written!r} marker {name!r}",
                                           self._source_start(t), count))
        distances = np.linalg.norm(tracks[0] - tracks[1], axis=1)
        frames = np.arange(start, end + 1, dtype=np.int64)
        seen = np.isfinite(distances)
        return Distance(joint_a=a, offset_a_m=np.zeros(3), joint_b=b, offset_b_m=np.zeros(3),
                        frames=frames[seen], distances_m=distances[seen],
                        weight=self._weight(t, "distance"))
