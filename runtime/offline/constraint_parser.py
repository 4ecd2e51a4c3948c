"""The part of the constraint-file parser that every model kind shares: the top level, the
likelihood scales, frame selection, cameras, projections, contacts and position targets.

A model kind's parser (`runtime.offline.constraint_file.BodyConstraintParser` for a skeleton,
`runtime.offline.point_constraint_file.PointConstraintParser` for a point model) subclasses
`ConstraintParser` and supplies only what differs: what a constraint names (``joint`` on a
skeleton, ``point`` on a point model) and how a name is looked up, whether points carry an
``offset``, the default scale of each constraint kind, the tables it takes (`TABLES`) and how
it reads the tables whose form differs (key frames, distances, tracks from files).

Every constraint is a Gaussian (or, with ``robust``, a Cauchy) likelihood of its residual,
with a scale ``sigma`` in the residual's unit: metres for positions, distances, contacts and
a key frame's root, radians for rotations (per pose feature for key frames), pixels for
projections. Its weight in the objective is ``1 / sigma^2`` (`solver.constraints`).

Top level::

    frames = 120      # required: length of the motion to synthesise, in frames (1 .. 1e6)
    fps = 30          # required: its frame rate, frames per second (0 < fps <= 10000)

``[sigmas]`` (optional): a scale per constraint kind overriding the model kind's defaults
(the kinds are the table names: ``keyframe``, ``position``, ``distance``, ``projection``,
``contact``, and for a skeleton ``pose``, ``orientation``, ``joint_angle``, ``retarget``).
Every constraint table also takes ``sigma``, which overrides ``[sigmas]`` for that constraint
alone. ``[weights]`` and ``weight`` say the same as ``1 / sigma^2`` (one of the two per kind
and per table).

Selecting frames: exactly one of ``frame = 10``, ``frames = [10, 20]`` (distinct) or
``start = 10`` with ``end = 40`` (inclusive). Every frame must lie in 0 .. frames-1.

``[cameras.NAME]`` -- pinhole cameras (OpenCV convention: the camera looks along its +Z, x to
the right, y down in the image), as in an Anipose ``calibration.toml``::

    matrix = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]   # intrinsics, pixels; last row 0, 0, 1
    rotation = [rx, ry, rz]       # Rodrigues vector world -> camera, radians
    translation = [tx, ty, tz]    # world -> camera, metres

so that ``pixel = dehomogenise(matrix @ (R(rotation) @ p_world + translation))``.

``[[projection]]`` -- a point's image position under a camera::

    joint = "Head"                # (point = "..." on a point model)
    offset = [0, 0, 0]            # optional, skeletons only
    camera = "front"              # a [cameras.NAME] of this file
    frame = 30                    # or frames / start + end
    pixel = [u, v]                # pixels, at every selected frame, or
    pixels = [[u, v], ...]        # one row per selected frame

``[[contact]]`` -- a point stays put from start to end (inclusive), e.g. a planted foot::

    joint = "LeftFoot"            # (point = "..." on a point model)
    offset = [0, 0, 0]            # optional, skeletons only
    start = 10
    end = 25
    ground = 0.0                  # optional: world height (Y) of the ground, metres
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from runtime.offline.constraint_sources import ReferencedFiles, names_text
from runtime.types.toml_table import TomlTable, describe, plural
from solver.constraints import ConstraintSet, Contact, PinholeCamera, PointPosition, Projection
from solver.errors import InputError
from solver.rotations import matrix_from_rotvec

__all__ = ["ConstraintParser", "TABLE_FIELDS", "FRAME_SELECT", "MAX_FRAMES", "MAX_FPS",
           "SCALE_KEYS"]

#: Longest motion a constraint file may ask for (over 9 hours at 30 fps).
MAX_FRAMES = 1_000_000
#: Highest frame rate a constraint file may ask for.
MAX_FPS = 10_000.0

FRAME_SELECT = ("frame", "frames", "start", "end")
#: The keys every constraint table takes for its likelihood's scale.
SCALE_KEYS = ("sigma", "weight")
_CAMERA_KEYS = ("matrix", "rotation", "translation")
#: Every constraint table: its name -> (its `ConstraintSet` field, a single table?).
TABLE_FIELDS = {
    "keyframes": ("keyframes", True), "pose": ("poses", False),
    "position": ("positions", False), "orientation": ("orientations", False),
    "joint_angle": ("joint_angles", False), "distance": ("distances", False),
    "projection": ("projections", False), "contact": ("contacts", False),
    "retarget": ("retarget", True),
}
#: The top-level keys that are not constraint tables.
_SETTINGS = ("frames", "fps", "sigmas", "weights", "cameras")


class ConstraintParser(ReferencedFiles):
    """One constraint file's validation (module docstring). Subclasses set `NAME_KEY`,
    `TABLES` and `index`, and are built with the model kind's default weights."""

    #: The key naming a constraint's point: "joint" or "point".
    NAME_KEY = "joint"
    #: The tables a model kind takes: table name -> its allowed keys. The table ``name`` is
    #: read by the method ``_name`` (one call per ``[[name]]``, or one for a single ``[name]``).
    TABLES: dict[str, tuple[str, ...]] = {}

    def __init__(self, doc: dict, base_dir: Path, source: str, default_weights: dict):
        self.doc = doc
        self.base_dir = base_dir
        self.source = source
        self.num_frames = 0
        self.fps = 1.0
        self.weights = dict(default_weights)
        self.cameras: dict[str, PinholeCamera] = {}
        self._bvh_cache: dict = {}
        self._track_cache: dict[tuple, object] = {}

    # --- what a subclass supplies -------------------------------------------------------------
    def index(self, name: str) -> int:
        """The index of a named point (KeyError with a message when there is none)."""
        raise NotImplementedError

    def _offset(self, t: TomlTable) -> np.ndarray:
        return np.zeros(3)

    # --- top level ----------------------------------------------------------------------------
    def run(self) -> ConstraintSet:
        top = TomlTable(self.source, "", self.doc, _SETTINGS + tuple(self.TABLES))
        top.require("frames", "the length of the motion to synthesise, in frames")
        self.num_frames = top.integer("frames")
        if not 1 <= self.num_frames <= MAX_FRAMES:
            raise top.error(f"frames must be 1 .. {MAX_FRAMES}, got {describe(top['frames'])}")
        top.require("fps", "the frame rate of the motion to synthesise")
        self.fps = top.positive("fps")
        if self.fps > MAX_FPS:
            raise top.error(f"fps {self.fps:g} is above the supported {MAX_FPS:g}")
        self._scales(top)
        if top.has("cameras"):
            self._cameras()
        parts = {}
        for key, allowed in self.TABLES.items():
            field, single = TABLE_FIELDS[key]
            parse = getattr(self, "_" + key)
            if single:
                parts[field] = (parse(self._single_table(key, allowed)) if top.has(key)
                                else None)
            else:
                parts[field] = tuple(parse(t) for t in self._tables(key, allowed))
        try:
            return ConstraintSet(self.num_frames, self.fps, **parts)
        except ValueError as exc:  # checked above already; kept so nothing else escapes
            raise InputError(self.source, str(exc)) from None

    def _single_table(self, key: str, allowed) -> TomlTable:
        value = self.doc[key]
        if not isinstance(value, dict):
            raise InputError(self.source, f"{key} must be a table [{key}], got "
                                          f"{describe(value)}")
        return TomlTable(self.source, f"[{key}]", value, allowed)

    def _tables(self, key: str, allowed) -> list[TomlTable]:
        if key not in self.doc:
            return []
        value = self.doc[key]
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise InputError(self.source, f"{key} must be written as [[{key}]] tables (an array "
                                          f"of tables), got {describe(value)}")
        return [TomlTable(self.source, f"[[{key}]] #{i + 1}", v, allowed)
                for i, v in enumerate(value)]

    # --- likelihood scales --------------------------------------------------------------------
    def _scales(self, top: TomlTable) -> None:
        """``[weights]`` and ``[sigmas]``: per-kind overrides of the defaults."""
        kinds = tuple(self.weights)
        given = {}
        for key in ("weights", "sigmas"):
            if top.has(key):
                t = self._single_table(key, kinds)
                for kind in t.values:
                    if kind in given:
                        raise t.error(f"{kind} is in both [weights] and [sigmas]: give one")
                    given[kind] = (t.positive(kind) if key == "weights"
                                   else self._weight_from_sigma(t, kind))
        self.weights.update(given)

    @staticmethod
    def _weight_from_sigma(t: TomlTable, key: str) -> float:
        sigma = t.positive(key)
        weight = sigma ** -2.0 if sigma > 1e-150 else float("inf")
        if not np.isfinite(weight):
            raise t.error(f"{key} {sigma:g} is too small to be a likelihood's scale")
        return weight

    def _weight(self, t: TomlTable, kind: str) -> float:
        """The constraint's weight 1 / sigma^2: its own ``sigma`` or ``weight``, or its
        kind's."""
        if t.has("sigma") and t.has("weight"):
            raise t.error("give sigma or weight (= 1 / sigma^2), not both")
        if t.has("sigma"):
            return self._weight_from_sigma(t, "sigma")
        return t.positive("weight") if t.has("weight") else self.weights[kind]

    # --- common pieces ------------------------------------------------------------------------
    def _joint(self, t: TomlTable, key: str | None = None, value=None) -> int:
        """The index of the point a table names under ``key`` (default `NAME_KEY`)."""
        key = self.NAME_KEY if key is None else key
        what = "a point name of the model" if self.NAME_KEY == "point" else ""
        name = t.string(key, t.require(key, what) if value is None else value)
        try:
            return self.index(name)
        except KeyError as exc:
            raise t.error(str(exc.args[0])) from None

    def _frame_list(self, t: TomlTable, key: str) -> np.ndarray:
        """A non-empty list of distinct motion frames."""
        value = t[key]
        if not isinstance(value, list) or not value:
            raise t.error(f"{key} must be a non-empty list of frame numbers, got "
                          f"{describe(value)}")
        frames = [t.index("frame", v, 0, self.num_frames - 1) for v in value]
        if len(set(frames)) != len(frames):
            dup = next(f for f in frames if frames.count(f) > 1)
            raise t.error(f"{key} lists frame {dup} twice")
        return np.array(frames, dtype=np.int64)

    def _range(self, t: TomlTable) -> tuple[int, int]:
        for key in ("start", "end"):
            t.require(key, "the first and last frame (inclusive)")
        start = t.index("start", t["start"], 0, self.num_frames - 1)
        end = t.index("end", t["end"], 0, self.num_frames - 1)
        if end < start:
            raise t.error(f"end {end} is before start {start}")
        return start, end

    def _select_frames(self, t: TomlTable) -> np.ndarray:
        """Exactly one of frame, frames, start + end."""
        forms = [k for k in ("frame", "frames") if t.has(k)]
        if t.has("start") or t.has("end"):
            forms.append("start/end")
        if len(forms) != 1:
            problem = "no frames" if not forms else f"both {forms[0]} and {forms[1]}"
            raise t.error(f"{problem}: give exactly one of frame = N, frames = [...] or "
                          "start = N with end = M")
        if forms[0] == "frame":
            return np.array([t.index("frame", t["frame"], 0, self.num_frames - 1)], np.int64)
        if forms[0] == "frames":
            return self._frame_list(t, "frames")
        start, end = self._range(t)
        return np.arange(start, end + 1, dtype=np.int64)

    def _one_or_rows(self, t: TomlTable, key: str, size: int, count: int, per: str) -> np.ndarray:
        """(count, size): one row of ``size`` numbers for all, or ``count`` rows."""
        value = t[key]
        if isinstance(value, list) and value and all(isinstance(v, list) for v in value):
            if len(value) != count:
                raise t.error(f"{key} has {plural(len(value), 'row')} but there "
                              f"{'is' if count == 1 else 'are'} {plural(count, per)} (give one "
                              f"row per {per}, or a single value for all)")
            return t.rows(key, size, count)
        if isinstance(value, list) and any(isinstance(v, list) for v in value):
            raise t.error(f"{key} mixes numbers and lists: give {size} numbers, or one row of "
                          f"{size} per {per}")
        return np.broadcast_to(t.vector(key, size), (count, size)).copy()

    def _distance_values(self, t: TomlTable, form: str, frames: np.ndarray) -> np.ndarray:
        """The target distances (metres) of a ``[[distance]]`` table over its frames, given as
        one ``distance`` or a list of ``distances`` (``form``), each >= 0."""
        if form == "distance":
            distances = np.full(len(frames), t.number("distance"))
        else:
            value = t["distances"]
            if not isinstance(value, list) or len(value) != len(frames):
                raise t.error(f"distances must be a list of {len(frames)} numbers (one per "
                              f"selected frame), got {describe(value)}")
            distances = np.array([t.number("distances", v) for v in value])
        if np.any(distances < 0):
            raise t.error(f"a distance must be >= 0, got {distances.min():g}")
        return distances

    # --- tables every model kind takes --------------------------------------------------------
    def _position(self, t: TomlTable) -> PointPosition:
        """``[[position]]``: inline targets, or a track from a file (the kinds the subclass's
        keys allow: c3d and csv markers, a bvh's joint)."""
        joint = self._joint(t)
        offset = self._offset(t)
        kinds = [k for k in ("target", "targets", "c3d", "csv", "bvh") if k in t.allowed]
        sources = [k for k in kinds if t.has(k)]
        if len(sources) != 1:
            problem = "no target" if not sources else f"both {sources[0]} and {sources[1]}"
            raise t.error(f"{problem}: give exactly one of {', '.join(kinds[:-1])} or "
                          f"{kinds[-1]}")
        kind = sources[0]
        allowed_with = {"marker": ("c3d", "csv"), "up": ("c3d",), "source_start":
                        ("c3d", "csv", "bvh"), "source_joint": ("bvh",),
                        "source_fps": ("csv",), "source_unit_m": ("csv",)}
        for key, with_kinds in allowed_with.items():
            if t.has(key) and kind not in with_kinds:
                raise t.error(f"{key} applies to {' or '.join(with_kinds)} only, not to {kind}")
        if kind in ("target", "targets"):
            frames = self._select_frames(t)
            if kind == "target":
                targets = np.broadcast_to(t.vector("target", 3), (len(frames), 3)).copy()
            else:
                value = t["targets"]
                if isinstance(value, list) and len(value) != len(frames):
                    raise t.error(f"targets has {plural(len(value), 'row')} but "
                                  f"{len(frames)} frames are selected (one row [x, y, z] per "
                                  "frame)")
                targets = t.rows("targets", 3, len(frames))
        else:
            if t.has("frame") or t.has("frames"):
                raise t.error(f"a {kind} track covers a range of frames: give start and end, "
                              "not frame/frames")
            start, end = self._range(t)
            frames = np.arange(start, end + 1, dtype=np.int64)
            source_start = self._source_start(t)
            if kind == "bvh":
                targets = self._bvh_points(t, offset, source_start, len(frames))
            else:
                targets = self._marker_points(t, kind, source_start, len(frames))
        robust = t.boolean("robust") if t.has("robust") else False
        return PointPosition(joint=joint, offset_m=offset, frames=frames,
                             targets_world_m=targets, weight=self._weight(t, "position"),
                             robust=robust)

    def _cameras(self) -> None:
        value = self.doc["cameras"]
        if not isinstance(value, dict):
            raise InputError(self.source, f"cameras must be a table of [cameras.NAME] tables, "
                                          f"got {describe(value)}")
        for name, cam in value.items():
            if not isinstance(cam, dict):
                raise InputError(self.source, f"[cameras]: {name!r} must be a camera table "
                                              f"[cameras.{name}], got {describe(cam)}")
            t = TomlTable(self.source, f"[cameras.{name}]", cam, _CAMERA_KEYS)
            for key in _CAMERA_KEYS:
                t.require(key, {"matrix": "the 3x3 intrinsics [[fx,0,cx],[0,fy,cy],[0,0,1]]",
                                "rotation": "the Rodrigues vector world -> camera, radians",
                                "translation": "world -> camera, metres"}[key])
            matrix = t.rows("matrix", 3, 3)
            if not np.array_equal(matrix[2], [0.0, 0.0, 1.0]):
                raise t.error(f"matrix must have the last row [0, 0, 1], got "
                              f"{describe(t['matrix'][2])}")
            if abs(np.linalg.det(matrix)) < 1e-12:
                raise t.error("matrix is singular (fx and fy must be non-zero)")
            self.cameras[name] = PinholeCamera(
                intrinsics=matrix, world2cam_rot=matrix_from_rotvec(t.vector("rotation", 3)),
                world2cam_t_m=t.vector("translation", 3))

    def _projection(self, t: TomlTable) -> Projection:
        joint = self._joint(t)
        offset = self._offset(t)
        name = t.string("camera", t.require("camera", "the name of a [cameras.NAME] table"))
        if name not in self.cameras:
            raise t.error(f"unknown camera {name!r}; this file defines: "
                          f"{names_text(list(self.cameras))}")
        frames = self._select_frames(t)
        forms = [k for k in ("pixel", "pixels") if t.has(k)]
        if len(forms) != 1:
            raise t.error("give exactly one of pixel = [u, v] or pixels = [[u, v], ...]")
        if forms[0] == "pixel":
            pixels = np.broadcast_to(t.vector("pixel", 2), (len(frames), 2)).copy()
        else:
            value = t["pixels"]
            if isinstance(value, list) and len(value) != len(frames):
                raise t.error(f"pixels has {plural(len(value), 'row')} but "
                              f"{len(frames)} frames are selected (one row [u, v] per frame)")
            pixels = t.rows("pixels", 2, len(frames))
        return Projection(joint=joint, offset_m=offset, camera=self.cameras[name],
                          frames=frames, pixels=pixels, weight=self._weight(t, "projection"))

    def _contact(self, t: TomlTable) -> Contact:
        joint = self._joint(t)
        offset = self._offset(t)
        start, end = self._range(t)
        ground = t.number("ground") if t.has("ground") else None
        return Contact(joint=joint, offset_m=offset, start=start, end=end,
                       ground_height_m=ground, weight=self._weight(t, "contact"))
