"""The constraint file: what the user asks of a synthesised motion, in TOML (paper §5.1).

`load_constraints` reads a file, `parse_constraints` its text (`runtime.constraint_summary`
says what came out, a line per constraint). The TOML is validated once, here at the edge, and
comes out as a typed `solver.constraints.ConstraintSet`: joints as indices into
the skeleton, frames as indices 0 .. frames-1 of the motion to synthesise, lengths in metres,
angles in radians, rotations as 3x3 matrices, in the world frame of `solver.conventions` (Y up,
right-handed). Every problem, in the file or in a file it refers to, is one
`solver.errors.InputError` naming the constraint file, the TOML table (``[keyframes]``,
``[[contact]] #2`` -- the second ``[[contact]]`` table, counting from 1) and, for a referenced
file, that file; TOML syntax errors carry their line. Unknown keys and tables are refused
everywhere (typo protection). No other exception escapes for any file content.

Relative file paths resolve against the folder of the constraint file (``base_dir``), never the
current directory.

Keys
----
Top level::

    frames = 120      # required: length of the motion to synthesise, in frames (1 .. 1e6)
    fps = 30          # required: its frame rate, frames per second (0 < fps <= 10000)

``[weights]`` (optional): per-kind weights overriding `solver.constraints.DEFAULT_WEIGHTS`,
keys ``keyframe``, ``pose``, ``position``, ``orientation``, ``joint_angle``, ``distance``,
``projection``, ``contact``, ``retarget``; positive numbers, per unit of each residual
(1/m^2, 1/rad^2, 1/pixel^2). Every constraint table below also takes ``weight`` (a positive
number), which overrides ``[weights]`` for that constraint alone.

Selecting frames (``[[pose]]``, ``[[position]]``, ``[[orientation]]``, ``[[joint_angle]]``,
``[[distance]]``, ``[[projection]]``): exactly one of ``frame = 10``, ``frames = [10, 20]``
(distinct) or ``start = 10`` with ``end = 40`` (inclusive). Every frame must lie in
0 .. frames-1.

Rotations (``[[orientation]]``, ``[[joint_angle]]``, the inline form of ``[[pose]]``): exactly
one of

* ``euler_deg = [z, y, x]`` degrees, with ``order = "ZYX"`` (optional, default ``"ZYX"``; one to
  three letters of XYZ, either case, multiplied left to right: ``"ZYX"`` is ``Rz @ Ry @ Rx``, so
  ``euler_deg = [0, 0, 90]`` is 90 degrees about X; ``order = "X"`` with ``euler_deg = [60]``
  is a one-axis angle);
* ``quat_wxyz = [w, x, y, z]`` (any non-zero length; normalised);
* ``rotvec_deg = [x, y, z]``: axis times angle, degrees.

The value is one rotation (used at every frame, or for every joint of a pose) or a list of them,
one per frame (one per joint for ``[[pose]]``).

Points on bones: ``joint = "LeftHand"`` (a joint name of the skeleton) and ``offset = [x, y,
z]`` (optional, default ``[0, 0, 0]``): metres, in the joint's frame.

``[keyframes]`` -- full key poses taken from a BVH::

    bvh = "keys.bvh"             # same joint names and parents as the skeleton (any order)
    frames = [0, 24, 48]         # motion frames of the key poses (distinct)
    source_frames = [0, 1, 2]    # optional: the BVH frames (0-based, of the file as it is,
                                 # not resampled) giving them; default 0 .. len(frames)-1
    weight = 1e4                 # optional

The BVH's local rotations of every joint and its root joint's world position (metres, the
unit inferred by `runtime.formats.bvh.infer_unit_m`) at those frames are the key poses.

``[[pose]]`` -- some joints' local rotations (relative to the parent) at some frames::

    frames = [10]                       # or frame / start + end
    joints = ["LeftArm", "LeftForeArm"] # distinct joint names
    bvh = "keys.bvh"                    # either: rotations from this BVH (each listed joint
    source_frames = [3]                 #   must have the same parent there), at these file
                                        #   frames (default 0 .. number of frames - 1), or
    euler_deg = [[0, 0, 30], [0, 0, 45]]  # a rotation (see above) per joint, all frames alike
    order = "ZYX"

``[[position]]`` -- a point on a bone at target world positions (metres, Y up)::

    joint = "LeftHand"
    offset = [0.0, 0.0, 0.0]      # optional
    frame = 40                    # with any frame selection:
    target = [0.3, 1.2, 0.5]      #   one target for every selected frame, or
    targets = [[x, y, z], ...]    #   one row per selected frame; or, for start .. end only,
                                  #   a track from a file, first file frame aligned with start:
    c3d = "take.c3d"              #   a C3D marker ...
    marker = "LFIN"               #   ... by label (prefix stripped)
    up = "z"                      #   optional: "y" or "z", for files without POINT:Y_SCREEN
    csv = "track.csv"             #   or a marker CSV (`runtime.formats.marker_csv`) ...
    source_fps = 30               #   optional: frame rate and metres per unit, needed for a
    source_unit_m = 0.18          #   blenderFace CSV (which stores neither)
    bvh = "source.bvh"            #   or the same point (joint + offset) computed by forward
    source_joint = "LeftHand"     #   kinematics on that BVH's own skeleton (optional: another
                                  #   joint name there; default: joint)
    source_start = 0              #   optional: the file frame (at the file's own rate) that
                                  #   aligns with start; default 0
    robust = false                # optional: robust loss (for measured markers)
    weight = 1e4                  # optional

File tracks at another frame rate are resampled to ``fps`` (`solver.resample`): linearly for
points, by slerp for BVH rotations. The track must cover start .. end. Missing samples (NaN)
stay missing: no target at that frame. Inline targets must be finite.

``[[orientation]]`` -- a joint's world rotation::

    joint = "Head"
    frame = 30                    # or frames / start + end
    euler_deg = [0, 90, 0]        # or quat_wxyz / rotvec_deg (see Rotations)
    order = "ZYX"

``[[joint_angle]]`` -- a joint's local rotation (relative to its parent): the same keys as
``[[orientation]]``.

``[[distance]]`` -- the distance between two body points::

    a = { joint = "LeftHand", offset = [0, 0, 0] }   # offset optional
    b = { joint = "RightHand" }
    frames = [50]                 # or frame / start + end
    distance = 0.4                # metres, >= 0, at every selected frame, or
    distances = [0.4, 0.5]        # one per selected frame

``[cameras.NAME]`` -- pinhole cameras (OpenCV convention: the camera looks along its +Z, x to
the right, y down in the image), as in an Anipose ``calibration.toml``::

    matrix = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]   # intrinsics, pixels; last row 0, 0, 1
    rotation = [rx, ry, rz]       # Rodrigues vector world -> camera, radians
    translation = [tx, ty, tz]    # world -> camera, metres

so that ``pixel = dehomogenise(matrix @ (R(rotation) @ p_world + translation))``.

``[[projection]]`` -- a body point's image position under a camera::

    joint = "Head"
    offset = [0, 0, 0]            # optional
    camera = "front"              # a [cameras.NAME] of this file
    frame = 30                    # or frames / start + end
    pixel = [u, v]                # pixels, at every selected frame, or
    pixels = [[u, v], ...]        # one row per selected frame

``[[contact]]`` -- a point stays put from start to end (inclusive), e.g. a planted foot::

    joint = "LeftFoot"
    offset = [0, 0, 0]            # optional
    start = 10
    end = 25
    ground = 0.0                  # optional: world height (Y) of the ground, metres

``[retarget]`` -- paper Eq. 16: stay close to a source motion frame by frame::

    bvh = "source.bvh"            # same joint names and parents as the skeleton (any order)
    source_start = 0              # optional: the file frame aligned with motion frame 0
    weight = 1.0                  # optional

The source is resampled to ``fps`` and must cover all ``frames`` frames.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from runtime.constraint_sources import ReferencedFiles, names_text
from runtime.markers import MarkerTrack
from solver.constraints import (DEFAULT_WEIGHTS, BoneOrientation, ConstraintSet, Contact,
                                Distance, JointAngle, KeyFrames, PartialPose, PinholeCamera,
                                PointPosition, Projection, Retarget)
from runtime.toml_table import TomlTable, decode_toml, describe, plural, read_toml_text
from solver.errors import InputError
from solver.rotations import matrix_from_euler, matrix_from_quat, matrix_from_rotvec
from solver.skeleton import Motion, Skeleton

__all__ = ["load_constraints", "parse_constraints", "MAX_FRAMES",
           "MAX_FPS"]

#: Longest motion a constraint file may ask for (over 9 hours at 30 fps).
MAX_FRAMES = 1_000_000
#: Highest frame rate a constraint file may ask for.
MAX_FPS = 10_000.0
#: Shortest quaternion accepted (it is normalised).
_MIN_QUAT_NORM = 1e-9

# --- the keys each table takes ----------------------------------------------------------------

_FRAME_SELECT = ("frame", "frames", "start", "end")
_ROTATION = ("euler_deg", "order", "quat_wxyz", "rotvec_deg")
_TOP_KEYS = ("frames", "fps", "weights", "keyframes", "pose", "position", "orientation",
             "joint_angle", "distance", "cameras", "projection", "contact", "retarget")
_KEYFRAME_KEYS = ("bvh", "frames", "source_frames", "weight")
_POSE_KEYS = _FRAME_SELECT + _ROTATION + ("joints", "bvh", "source_frames", "weight")
_POSITION_KEYS = _FRAME_SELECT + (
    "joint", "offset", "target", "targets", "c3d", "csv", "bvh", "marker", "up",
    "source_start", "source_joint", "source_fps", "source_unit_m", "robust", "weight")
_ORIENTATION_KEYS = _FRAME_SELECT + _ROTATION + ("joint", "weight")
_DISTANCE_KEYS = _FRAME_SELECT + ("a", "b", "distance", "distances", "weight")
_POINT_KEYS = ("joint", "offset")
_CAMERA_KEYS = ("matrix", "rotation", "translation")
_PROJECTION_KEYS = _FRAME_SELECT + ("joint", "offset", "camera", "pixel", "pixels", "weight")
_CONTACT_KEYS = ("joint", "offset", "start", "end", "ground", "weight")
_RETARGET_KEYS = ("bvh", "source_start", "weight")


# --- public API -------------------------------------------------------------------------------

def load_constraints(path, skeleton: Skeleton) -> ConstraintSet:
    """Read and validate a constraint file (TOML, UTF-8) for a motion of ``skeleton``.

    Relative paths inside resolve against the file's folder. Raises `InputError` naming the
    file (and nothing else) for a missing, unreadable or invalid file.
    """
    text = read_toml_text(path, "constraint file")
    return parse_constraints(text, skeleton, Path(os.path.abspath(path)).parent, str(path))


def parse_constraints(text: str, skeleton: Skeleton, base_dir: Path, source: str
                      ) -> ConstraintSet:
    """Validate the text of a constraint file (module docstring) and build its constraints.

    text : the TOML
    skeleton : the skeleton of the motion to synthesise (joint names are looked up in it)
    base_dir : folder that relative file paths resolve against (the constraint file's)
    source : what to call the file in messages
    Raises `InputError` naming ``source`` for any problem, and nothing else.
    """
    source = str(source)
    doc = decode_toml(text, source)
    return _Parser(doc, skeleton, Path(base_dir), source).run()


# --- the parser -------------------------------------------------------------------------------

class _Parser(ReferencedFiles):
    def __init__(self, doc: dict, skeleton: Skeleton, base_dir: Path, source: str):
        self.doc = doc
        self.skeleton = skeleton
        self.base_dir = base_dir
        self.source = source
        self.num_frames = 0
        self.fps = 1.0
        self.weights = dict(DEFAULT_WEIGHTS)
        self.cameras: dict[str, PinholeCamera] = {}
        self._bvh_cache: dict[str, Motion] = {}
        self._track_cache: dict[tuple, MarkerTrack] = {}

    # --- top level ----------------------------------------------------------------------------
    def run(self) -> ConstraintSet:
        top = TomlTable(self.source, "", self.doc, _TOP_KEYS)
        top.require("frames", "the length of the motion to synthesise, in frames")
        self.num_frames = top.integer("frames")
        if not 1 <= self.num_frames <= MAX_FRAMES:
            raise top.error(f"frames must be 1 .. {MAX_FRAMES}, got {describe(top['frames'])}")
        top.require("fps", "the frame rate of the motion to synthesise")
        self.fps = top.positive("fps")
        if self.fps > MAX_FPS:
            raise top.error(f"fps {self.fps:g} is above the supported {MAX_FPS:g}")
        if top.has("weights"):
            self._weights(self._single_table("weights", tuple(DEFAULT_WEIGHTS)))
        if top.has("cameras"):
            self._cameras()
        keyframes = None
        if top.has("keyframes"):
            keyframes = self._keyframes(self._single_table("keyframes", _KEYFRAME_KEYS))
        kwargs = dict(
            poses=tuple(self._pose(t) for t in self._tables("pose", _POSE_KEYS)),
            positions=tuple(self._position(t) for t in self._tables("position", _POSITION_KEYS)),
            orientations=tuple(self._orientation(t, world=True) for t in
                               self._tables("orientation", _ORIENTATION_KEYS)),
            joint_angles=tuple(self._orientation(t, world=False) for t in
                               self._tables("joint_angle", _ORIENTATION_KEYS)),
            distances=tuple(self._distance(t) for t in self._tables("distance", _DISTANCE_KEYS)),
            projections=tuple(self._projection(t) for t in
                              self._tables("projection", _PROJECTION_KEYS)),
            contacts=tuple(self._contact(t) for t in self._tables("contact", _CONTACT_KEYS)),
        )
        retarget = None
        if top.has("retarget"):
            retarget = self._retarget(self._single_table("retarget", _RETARGET_KEYS))
        try:
            return ConstraintSet(self.num_frames, self.fps, keyframes=keyframes,
                                 retarget=retarget, **kwargs)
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

    def _weights(self, t: TomlTable) -> None:
        for key in t.values:
            self.weights[key] = t.positive(key)

    def _weight(self, t: TomlTable, kind: str) -> float:
        return t.positive("weight") if t.has("weight") else self.weights[kind]

    # --- common pieces ------------------------------------------------------------------------
    def _joint(self, t: TomlTable, key: str = "joint", value=None) -> int:
        name = t.string(key, t.require(key) if value is None else value)
        try:
            return self.skeleton.index(name)
        except KeyError as exc:
            raise t.error(str(exc.args[0])) from None

    def _offset(self, t: TomlTable) -> np.ndarray:
        return t.vector("offset", 3) if t.has("offset") else np.zeros(3)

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

    def _rotations(self, t: TomlTable, count: int, per: str) -> np.ndarray:
        """(count, 3, 3) from one of euler_deg (+ order), quat_wxyz, rotvec_deg: one rotation
        for all, or a list of ``count`` (one per ``per``)."""
        forms = [k for k in ("euler_deg", "quat_wxyz", "rotvec_deg") if t.has(k)]
        if len(forms) != 1:
            problem = "no rotation" if not forms else f"both {forms[0]} and {forms[1]}"
            raise t.error(f"{problem}: give exactly one of euler_deg (with order), quat_wxyz "
                          "or rotvec_deg")
        key = forms[0]
        if t.has("order") and key != "euler_deg":
            raise t.error(f"order applies to euler_deg only, not to {key}")
        if key == "euler_deg":
            order = "ZYX"
            if t.has("order"):
                order = t.string("order").upper()
                if not 1 <= len(order) <= 3 or any(c not in "XYZ" for c in order):
                    raise t.error(f"order must be one to three of the letters X, Y, Z (e.g. "
                                  f"\"ZYX\"), got {describe(t['order'])}")
            size = len(order)
        else:
            size = 4 if key == "quat_wxyz" else 3
        values = self._one_or_rows(t, key, size, count, per)
        if key == "euler_deg":
            return matrix_from_euler(np.radians(values), order)
        if key == "rotvec_deg":
            return matrix_from_rotvec(np.radians(values))
        norms = np.linalg.norm(values, axis=-1)
        if np.any(~(norms > _MIN_QUAT_NORM)) or not np.all(np.isfinite(norms)):
            raise t.error("quat_wxyz must be a non-zero quaternion (w, x, y, z)")
        return matrix_from_quat(values / norms[:, None])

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

    # --- constraint tables --------------------------------------------------------------------
    def _keyframes(self, t: TomlTable) -> KeyFrames:
        t.require("bvh", "the BVH file the key poses are taken from")
        t.require("frames", "the motion frames of the key poses")
        frames = self._frame_list(t, "frames")
        motion, written = self._bvh(t)
        perm = self._joint_permutation(t, motion, written)
        src = self._source_frames(t, len(frames), motion.num_frames, written)
        return KeyFrames(frames=frames, rot_local=motion.rot_local[src][:, perm],
                         root_pos_world_m=motion.pos_local_m[src, perm[0]].copy(),
                         weight=self._weight(t, "keyframe"))

    def _pose(self, t: TomlTable) -> PartialPose:
        frames = self._select_frames(t)
        value = t.require("joints", "the names of the joints whose rotations are given")
        if not isinstance(value, list) or not value:
            raise t.error(f"joints must be a non-empty list of joint names, got "
                          f"{describe(value)}")
        joints = [self._joint(t, "each value of joints", v) for v in value]
        if len(set(joints)) != len(joints):
            dup = next(j for j in joints if joints.count(j) > 1)
            raise t.error(f"joints lists {self.skeleton.names[dup]!r} twice")
        rotation_keys = [k for k in _ROTATION if t.has(k)]
        if t.has("bvh"):
            if rotation_keys:
                raise t.error(f"give either bvh or {rotation_keys[0]}, not both")
            motion, written = self._bvh(t)
            file_joints = []
            for j in joints:
                name = self.skeleton.names[j]
                if name not in motion.skeleton.names:
                    raise t.error(f"bvh {written!r} has no joint {name!r}; it has: "
                                  f"{names_text(motion.skeleton.names)}")
                jf = motion.skeleton.names.index(name)
                self._check_parent(t, motion, written, j, jf)
                file_joints.append(jf)
            src = self._source_frames(t, len(frames), motion.num_frames, written)
            rot = motion.rot_local[src][:, file_joints]
        else:
            if t.has("source_frames"):
                raise t.error("source_frames applies to bvh only")
            if not rotation_keys:
                raise t.error("give the rotations: bvh = \"file.bvh\", or one of euler_deg "
                              "(with order), quat_wxyz or rotvec_deg (one per joint)")
            per_joint = self._rotations(t, len(joints), "joint")
            rot = np.broadcast_to(per_joint, (len(frames),) + per_joint.shape).copy()
        return PartialPose(frames=frames, joints=np.array(joints, dtype=np.int64),
                           rot_local=np.array(rot, dtype=float), weight=self._weight(t, "pose"))

    def _position(self, t: TomlTable) -> PointPosition:
        joint = self._joint(t)
        offset = self._offset(t)
        sources = [k for k in ("target", "targets", "c3d", "csv", "bvh") if t.has(k)]
        if len(sources) != 1:
            problem = "no target" if not sources else f"both {sources[0]} and {sources[1]}"
            raise t.error(f"{problem}: give exactly one of target, targets, c3d, csv or bvh")
        kind = sources[0]
        allowed_with = {"marker": ("c3d", "csv"), "up": ("c3d",), "source_start":
                        ("c3d", "csv", "bvh"), "source_joint": ("bvh",),
                        "source_fps": ("csv",), "source_unit_m": ("csv",)}
        for key, kinds in allowed_with.items():
            if t.has(key) and kind not in kinds:
                raise t.error(f"{key} applies to {' or '.join(kinds)} only, not to {kind}")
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

    def _orientation(self, t: TomlTable, world: bool):
        joint = self._joint(t)
        frames = self._select_frames(t)
        rot = self._rotations(t, len(frames), "frame")
        if world:
            return BoneOrientation(joint=joint, frames=frames, rot_world=rot,
                                   weight=self._weight(t, "orientation"))
        return JointAngle(joint=joint, frames=frames, rot_local=rot,
                          weight=self._weight(t, "joint_angle"))

    def _body_point(self, t: TomlTable, key: str) -> tuple[int, np.ndarray]:
        value = t.require(key, "a body point { joint = \"Name\", offset = [x, y, z] }")
        if not isinstance(value, dict):
            raise t.error(f"{key} must be an inline table {{ joint = \"Name\", offset = [x, y, "
                          f"z] }}, got {describe(value)}")
        point = TomlTable(self.source, f"{t.label}: {key}", value, _POINT_KEYS)
        return self._joint(point), self._offset(point)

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

    def _distance(self, t: TomlTable) -> Distance:
        joint_a, offset_a = self._body_point(t, "a")
        joint_b, offset_b = self._body_point(t, "b")
        frames = self._select_frames(t)
        forms = [k for k in ("distance", "distances") if t.has(k)]
        if len(forms) != 1:
            raise t.error("give exactly one of distance (metres) or distances (one per frame)")
        distances = self._distance_values(t, forms[0], frames)
        return Distance(joint_a=joint_a, offset_a_m=offset_a, joint_b=joint_b,
                        offset_b_m=offset_b, frames=frames, distances_m=distances,
                        weight=self._weight(t, "distance"))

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

    def _retarget(self, t: TomlTable) -> Retarget:
        t.require("bvh", "the source motion")
        motion, written = self._bvh(t)
        perm = self._joint_permutation(t, motion, written)
        span = self._motion_span(t, motion, written, self._source_start(t), self.num_frames)
        return Retarget(rot_local=span.rot_local[:, perm].copy(),
                        weight=self._weight(t, "retarget"))
