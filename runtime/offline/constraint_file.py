"""The constraint file: what the user asks of a synthesised motion, in TOML (paper §5.1).

`load_constraints` reads a file, `parse_constraints` its text (`runtime.offline.constraint_summary`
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
The top level (``frames``, ``fps``), the likelihood scales (``[sigmas]``, ``sigma`` in every
table; or ``[weights]``, ``weight`` as ``1 / sigma^2``), frame selection, ``[cameras.NAME]``,
``[[projection]]`` and ``[[contact]]`` are common to every model kind:
`runtime.offline.constraint_parser`. A skeleton's default scales are
`solver.constraints.DEFAULT_SIGMAS`.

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
    sigma = 0.001                # optional: metres (root) and radians; or weight = 1e6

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
    sigma = 0.01                  # optional: metres; or weight = 1e4 (= 1 / sigma^2)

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

``[retarget]`` -- paper Eq. 16: stay close to a source motion frame by frame::

    bvh = "source.bvh"            # same joint names and parents as the skeleton (any order)
    source_start = 0              # optional: the file frame aligned with motion frame 0
    sigma = 1.0                   # optional: radians per pose feature

The source is resampled to ``fps`` and must cover all ``frames`` frames.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from runtime.offline.constraint_parser import (FRAME_SELECT, MAX_FPS, MAX_FRAMES, SCALE_KEYS,
                                       ConstraintParser)
from runtime.offline.constraint_sources import names_text
from runtime.types.toml_table import TomlTable, decode_toml, describe, read_toml_text
from solver.constraints import (DEFAULT_WEIGHTS, BoneOrientation, ConstraintSet, Distance,
                                KeyFrames, PartialPose, Retarget)
from solver.rotations import matrix_from_euler, matrix_from_quat, matrix_from_rotvec
from solver.skeleton import Skeleton

__all__ = ["BodyConstraintParser", "load_constraints", "parse_constraints", "MAX_FRAMES",
           "MAX_FPS"]

#: Shortest quaternion accepted (it is normalised).
_MIN_QUAT_NORM = 1e-9

# --- the keys each table takes ----------------------------------------------------------------

_ROTATION = ("euler_deg", "order", "quat_wxyz", "rotvec_deg")
_KEYFRAME_KEYS = ("bvh", "frames", "source_frames") + SCALE_KEYS
_POSE_KEYS = FRAME_SELECT + _ROTATION + ("joints", "bvh", "source_frames") + SCALE_KEYS
_POSITION_KEYS = FRAME_SELECT + (
    "joint", "offset", "target", "targets", "c3d", "csv", "bvh", "marker", "up",
    "source_start", "source_joint", "source_fps", "source_unit_m", "robust") + SCALE_KEYS
_ORIENTATION_KEYS = FRAME_SELECT + _ROTATION + ("joint",) + SCALE_KEYS
_DISTANCE_KEYS = FRAME_SELECT + ("a", "b", "distance", "distances") + SCALE_KEYS
_POINT_KEYS = ("joint", "offset")
_PROJECTION_KEYS = FRAME_SELECT + ("joint", "offset", "camera", "pixel", "pixels") + SCALE_KEYS
_CONTACT_KEYS = ("joint", "offset", "start", "end", "ground") + SCALE_KEYS
_RETARGET_KEYS = ("bvh", "source_start") + SCALE_KEYS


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
    return BodyConstraintParser(doc, skeleton, Path(base_dir), source).run()


# --- the parser -------------------------------------------------------------------------------

class BodyConstraintParser(ConstraintParser):
    """A constraint file on a skeleton: joints with offsets, key poses and tracks from BVH."""

    NAME_KEY = "joint"
    TABLES = {"keyframes": _KEYFRAME_KEYS, "pose": _POSE_KEYS, "position": _POSITION_KEYS,
              "orientation": _ORIENTATION_KEYS, "joint_angle": _ORIENTATION_KEYS,
              "distance": _DISTANCE_KEYS, "projection": _PROJECTION_KEYS,
              "contact": _CONTACT_KEYS, "retarget": _RETARGET_KEYS}

    def __init__(self, doc: dict, skeleton: Skeleton, base_dir: Path, source: str):
        super().__init__(doc, base_dir, source, DEFAULT_WEIGHTS)
        self.skeleton = skeleton

    def index(self, name: str) -> int:
        return self.skeleton.index(name)

    def _orientation(self, t: TomlTable) -> BoneOrientation:
        return self._rotation_constraint(t, world=True)

    def _joint_angle(self, t: TomlTable) -> PartialPose:
        return self._rotation_constraint(t, world=False)

    def _offset(self, t: TomlTable) -> np.ndarray:
        return t.vector("offset", 3) if t.has("offset") else np.zeros(3)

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

    def _rotation_constraint(self, t: TomlTable, world: bool):
        joint = self._joint(t)
        frames = self._select_frames(t)
        rot = self._rotations(t, len(frames), "frame")
        if world:
            return BoneOrientation(joint=joint, frames=frames, rot_world=rot,
                                   weight=self._weight(t, "orientation"))
        return PartialPose(frames=frames, joints=np.array([joint], dtype=np.int64),
                           rot_local=rot[:, None], weight=self._weight(t, "joint_angle"))

    def _body_point(self, t: TomlTable, key: str) -> tuple[int, np.ndarray]:
        value = t.require(key, "a body point { joint = \"Name\", offset = [x, y, z] }")
        if not isinstance(value, dict):
            raise t.error(f"{key} must be an inline table {{ joint = \"Name\", offset = [x, y, "
                          f"z] }}, got {describe(value)}")
        point = TomlTable(self.source, f"{t.label}: {key}", value, _POINT_KEYS)
        return self._joint(point), self._offset(point)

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

    def _retarget(self, t: TomlTable) -> Retarget:
        t.require("bvh", "the source motion")
        motion, written = self._bvh(t)
        perm = self._joint_permutation(t, motion, written)
        span = self._motion_span(t, motion, written, self._source_start(t), self.num_frames)
        return Retarget(rot_local=span.rot_local[:, perm].copy(),
                        weight=self._weight(t, "retarget"))
