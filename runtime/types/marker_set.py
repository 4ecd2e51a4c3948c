"""The marker set: which skeleton joint each marker rides on, and where (README, "Marker sets
and recorded tracks").

A TOML file with one table per marker (UTF-8)::

    [markers.LFWT]
    joint = "Hips"               # required: a joint name of the skeleton
    offset = [0.135, 0.0, 0.10]  # optional, default [0, 0, 0]: metres, in the joint's frame

The marker's name is the table's name; it is matched by name to the labels of a recording
(C3D labels with their subject prefix stripped) and of a live source. The order of the tables is
the marker set's order: the order of `MarkerSet.names` and of every
`runtime.types.frames.MarkerFrame` made for it. Unknown keys and tables are refused (typo
protection); every problem is one `solver.errors.InputError` naming the file and the table, with the
line for TOML syntax errors.

Examples: ``recordings/markersets/six_joint_centres.toml`` (six joint centres, for synthetic
sparse input) and ``recordings/markersets/cmu41.toml`` (the 41 CMU Vicon markers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The constraint file's TOML edge helpers: syntax errors with their line, unknown keys with a
# suggestion, typed getters whose errors name the file and the table.
from runtime.types.markers import marker_index
from runtime.types.toml_table import (TomlTable, decode_toml, describe, point_text, read_toml_text,
                                toml_key, toml_value)
from solver.errors import InputError
from solver.frozen import set_frozen
from solver.limits import MAX_MARKER_OFFSET_M, beyond
from solver.skeleton import Skeleton

__all__ = ["MarkerSet", "load_marker_set", "parse_marker_set", "marker_set_summary",
           "marker_set_text"]

_TOP_KEYS = ("markers",)
_MARKER_KEYS = ("joint", "offset")


@dataclass(frozen=True, eq=False)
class MarkerSet:
    """Markers fixed on the bones of a skeleton.

    names : tuple of M unique, non-empty str (no leading or trailing white space), the marker
        set's order
    joints : (M,) int64, the joint index (into the skeleton the set was loaded for) each marker
        rides on
    offsets_m : (M, 3) float64, each marker in its joint's frame, metres, finite
    source : the file it came from, for messages
    Arrays are stored read-only. ValueError for inconsistent fields.
    """

    names: tuple[str, ...]
    joints: np.ndarray
    offsets_m: np.ndarray
    source: str = "<marker set>"

    def __post_init__(self):
        names = tuple(self.names)
        if not names:
            raise ValueError(f"{self.source}: a marker set needs at least one marker")
        if not all(isinstance(n, str) and n and n == n.strip() for n in names):
            raise ValueError(f"{self.source}: marker names must be non-empty strings without "
                             "surrounding white space")
        if len(set(names)) != len(names):
            raise ValueError(f"{self.source}: duplicate marker names")
        joints = np.array(self.joints, dtype=np.int64)
        offsets = np.array(self.offsets_m, dtype=np.float64)
        if joints.shape != (len(names),) or offsets.shape != (len(names), 3):
            raise ValueError(f"{self.source}: joints must be ({len(names)},) and offsets_m "
                             f"({len(names)}, 3), got {joints.shape} and {offsets.shape}")
        if np.any(joints < 0):
            raise ValueError(f"{self.source}: joint indices must be >= 0")
        if not np.all(np.isfinite(offsets)):
            raise ValueError(f"{self.source}: offsets_m must be finite")
        set_frozen(self, names=names, joints=joints, offsets_m=offsets, source=str(self.source))

    @property
    def num_markers(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of a marker by name (`runtime.types.markers.marker_index`)."""
        return marker_index(self.names, name, self.source)


def load_marker_set(path, skeleton: Skeleton) -> MarkerSet:
    """Read and validate a marker set file (module docstring) for ``skeleton``.

    Raises `InputError` naming the file (and nothing else) for a missing, unreadable or invalid
    file.
    """
    return parse_marker_set(read_toml_text(path, "marker set file"), skeleton, str(path))


def parse_marker_set(text: str, skeleton: Skeleton, source: str = "<marker set>") -> MarkerSet:
    """Validate the text of a marker set file; `InputError` naming ``source`` for any problem."""
    source = str(source)
    doc = decode_toml(text, source)
    top = TomlTable(source, "", doc, _TOP_KEYS)
    markers = top.require("markers", "one [markers.NAME] table per marker, e.g. [markers.LFWT] "
                                     'with joint = "Hips"')
    if not isinstance(markers, dict):
        raise top.error(f"markers must be written as [markers.NAME] tables, got "
                        f"{describe(markers)}")
    if not markers:
        raise top.error("no markers: give at least one [markers.NAME] table")
    names, joints, offsets = [], [], []
    for name, values in markers.items():
        shown = name if len(name) <= 40 else name[:37] + "..."
        label = f"[markers.{shown}]"
        if not isinstance(values, dict):
            raise InputError(source, f"{label}: must be a table with joint = \"...\" and "
                                     f"offset = [x, y, z], got {describe(values)}")
        t = TomlTable(source, label, values, _MARKER_KEYS)
        if not name or name != name.strip():
            raise t.error("a marker name must be non-empty, without leading or trailing white "
                          "space (it is matched to recording labels exactly)")
        joint_name = t.string("joint", t.require("joint", "the name of the joint the marker "
                                                          "rides on"))
        try:
            joints.append(skeleton.index(joint_name))
        except KeyError as exc:
            raise t.error(str(exc.args[0])) from None
        offset = t.vector("offset", 3) if t.has("offset") else np.zeros(3)
        if beyond(offset, MAX_MARKER_OFFSET_M):
            raise t.error(f"offset is {np.abs(offset).max():.3g} m from the joint; a marker "
                          f"sits within {MAX_MARKER_OFFSET_M:g} m of it (metres, in the "
                          "joint's frame)")
        offsets.append(offset)
        names.append(name)
    # TOML keys are unique, so names are too; MarkerSet re-checks.
    return MarkerSet(tuple(names), np.array(joints), np.array(offsets), source)


def marker_set_summary(marker_set: MarkerSet, skeleton: Skeleton) -> str:
    """A header line and one line per marker: the joint it rides on and its offset."""
    def name(j) -> str:
        j = int(j)
        return skeleton.names[j] if 0 <= j < skeleton.num_joints else f"joint {j}"

    joints = sorted(set(int(j) for j in marker_set.joints))
    lines = [f"marker set {marker_set.source}: {marker_set.num_markers} markers on "
             f"{len(joints)} joints"]
    width = max(len(n) for n in marker_set.names)
    for marker, joint, offset in zip(marker_set.names, marker_set.joints,
                                     marker_set.offsets_m):
        lines.append(f"  {marker:<{width}}  {point_text(name, joint, offset)}")
    return "\n".join(lines)


def marker_set_text(marker_set: MarkerSet, skeleton: Skeleton, comment: str = "") -> str:
    """The marker set as a file of the module docstring's form (offsets to 0.01 mm), which
    `parse_marker_set` reads back; ``comment``'s lines head it as TOML comments."""
    lines = [f"# {line}".rstrip() for line in comment.splitlines()]
    for name, joint, offset in zip(marker_set.names, marker_set.joints, marker_set.offsets_m):
        lines += ["", f"[markers.{toml_key(name)}]",
                  f"joint = {toml_value(skeleton.names[int(joint)])}",
                  "offset = [" + ", ".join(f"{v:.5f}" for v in offset) + "]"]
    return "\n".join(lines).lstrip("\n") + "\n"
