"""A BVH (Biovision hierarchy) file's content, and writing it as text.

A BVH file has a ``HIERARCHY`` section (a tree of ``ROOT``/``JOINT`` blocks, each with an
``OFFSET``, optional ``CHANNELS`` and optional ``End Site``) and a ``MOTION`` section
(``Frames:``, ``Frame Time:`` and one line of channel values per frame). `BvhFile` holds it
verbatim, in file units and degrees; `runtime.formats.bvh_parse` reads the text,
`runtime.formats.bvh_motion` converts to and from `Motion`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, NamedTuple

import numpy as np

from solver.files import atomic_write_bytes
from solver.frozen import set_frozen

__all__ = ["BvhJoint", "BvhFile", "CHANNELS", "ChannelColumns", "channel_columns", "tree_walk",
           "format_rows", "format_bvh", "write_bvh"]

#: The six BVH channel names, keyed by their lower-case spelling (the parser ignores case).
CHANNELS = {name.lower(): name for name in
             (f"{axis}{kind}" for kind in ("position", "rotation") for axis in "XYZ")}


def _vector(value, what: str) -> np.ndarray:
    """A float copy of a length-3 vector; ValueError otherwise."""
    vector = np.array(value, dtype=float)
    if vector.shape != (3,):
        raise ValueError(f"{what} must have shape (3,), got {vector.shape}")
    return vector


@dataclass(frozen=True, eq=False)
class BvhJoint:
    """One ``ROOT``/``JOINT`` block of a BVH hierarchy, in raw file units.

    Attributes
    ----------
    name : str
        Joint name: non-empty, no braces, words separated by single spaces.
    parent : int
        Index of the parent joint in `BvhFile.joints`, ``-1`` for the root.
    offset : (3,) float
        ``OFFSET``: the joint's rest position in its parent's frame, file units.
    channels : tuple of str
        ``CHANNELS`` in file order, any subset of ``Xposition Yposition Zposition Xrotation
        Yrotation Zrotation`` without repeats, possibly empty.
    end_site : (3,) float or None
        ``End Site`` ``OFFSET`` in the joint's frame, file units, or None.
    """

    name: str
    parent: int
    offset: np.ndarray
    channels: tuple[str, ...]
    end_site: np.ndarray | None

    def __post_init__(self):
        if (not isinstance(self.name, str) or not self.name or "{" in self.name
                or "}" in self.name or " ".join(self.name.split()) != self.name):
            raise ValueError(f"joint name {self.name!r} cannot be written to BVH: it must be "
                             "non-empty, without braces, with single spaces between words")
        channels = tuple(self.channels)
        unknown = [c for c in channels if c not in CHANNELS.values()]
        if unknown or len(set(channels)) != len(channels):
            raise ValueError(f"joint {self.name!r}: bad channels {channels}")
        set_frozen(self, parent=int(self.parent), offset=_vector(self.offset, "offset"),
                   channels=channels)
        if self.end_site is not None:
            set_frozen(self, end_site=_vector(self.end_site, "end_site"))


@dataclass(frozen=True, eq=False)
class BvhFile:
    """The content of a BVH file, verbatim: file units and degrees.

    Attributes
    ----------
    joints : tuple of BvhJoint, length J
        In file order: depth-first, each parent before its children, the root first.
    frame_time_s : float
        ``Frame Time:``, seconds per frame, > 0.
    frames : (T, C) float64
        Channel values, one row per frame; columns are the joints' channels in joint order
        (C = total channel count). Degrees for rotations, file units for positions.
    """

    joints: tuple[BvhJoint, ...]
    frame_time_s: float
    frames: np.ndarray

    def __post_init__(self):
        joints = tuple(self.joints)
        if not joints:
            raise ValueError("a BVH file needs at least one joint")
        for _ in tree_walk([j.parent for j in joints]):
            pass  # raises unless the joints are in depth-first file order
        if len({j.name for j in joints}) != len(joints):
            raise ValueError("joint names must be unique")
        frame_time = float(self.frame_time_s)
        if not (np.isfinite(frame_time) and frame_time > 0.0):
            raise ValueError(f"frame_time_s must be positive, got {frame_time}")
        frames = np.array(self.frames, dtype=float)
        num_channels = sum(len(j.channels) for j in joints)
        if frames.ndim != 2 or frames.shape[1] != num_channels:
            raise ValueError(f"frames must be (T, {num_channels}), got {frames.shape}")
        set_frozen(self, joints=joints, frame_time_s=frame_time, frames=frames)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def parents(self) -> np.ndarray:
        """(J,) int, ``-1`` for the root."""
        return np.array([j.parent for j in self.joints], dtype=np.int64)

    @property
    def num_frames(self) -> int:
        return self.frames.shape[0]

    @property
    def num_channels(self) -> int:
        return self.frames.shape[1]


def tree_walk(parents) -> Iterator[tuple[bool, int]]:
    """Open and close events of the joint blocks, in file order.

    Parameters
    ----------
    parents : sequence of int, length J
        ``-1`` for the root (joint 0 only).

    Yields
    ------
    (True, j) when joint j's block opens, (False, j) when it closes (after its subtree).

    Raises
    ------
    ValueError
        If the joints are not in depth-first order (each parent must be the previous joint or
        one of its ancestors) or there is not exactly one root, first.
    """
    open_blocks: list[int] = []
    for j, parent in enumerate(parents):
        while open_blocks and open_blocks[-1] != parent:
            yield False, open_blocks.pop()
        if (parent < 0) != (j == 0) or (j > 0 and not open_blocks):
            raise ValueError(f"joint {j} (parent {parent}): joints must be in depth-first file "
                             "order with a single root first")
        yield True, j
        open_blocks.append(j)
    while open_blocks:
        yield False, open_blocks.pop()


class ChannelColumns(NamedTuple):
    """Where one joint's channels sit in a frame row."""

    rot_cols: list[int]    # columns of the rotation channels, in file order
    rot_order: str         # their axes, e.g. "ZYX" (the `matrix_from_euler` order)
    pos_cols: list[int]    # columns of the position channels
    pos_axes: list[int]    # their axes, 0/1/2 for X/Y/Z


def channel_columns(bvh: BvhFile) -> list[ChannelColumns]:
    """Per joint, the frame columns of its rotation and position channels."""
    layout, start = [], 0
    for joint in bvh.joints:
        rot = [(start + k, c[0]) for k, c in enumerate(joint.channels) if c.endswith("rotation")]
        pos = [(start + k, "XYZ".index(c[0])) for k, c in enumerate(joint.channels)
               if c.endswith("position")]
        layout.append(ChannelColumns([col for col, _ in rot], "".join(axis for _, axis in rot),
                               [col for col, _ in pos], [axis for _, axis in pos]))
        start += len(joint.channels)
    return layout


# --- writing --------------------------------------------------------------------------------

def format_rows(values: np.ndarray) -> list[str]:
    """Rows of numbers as text lines, shortest round-trip form, ``5.0`` written ``5``.

    values : (N, K) finite floats -> N strings. ``float(word)`` gives back each value exactly.
    """
    text = "\n".join([" ".join(map(float.__repr__, row)) for row in values.tolist()]) + "\n"
    # repr ends in ".0" exactly when the value is a whole number below 1e16.
    return text.replace(".0 ", " ").replace(".0\n", "\n").split("\n")[:-1]


def format_bvh(bvh: BvhFile) -> str:
    """The text of a BVH file, tab-indented like the CMU files.

    ``parse_bvh(format_bvh(b))`` gives back bit-identical offsets, end sites, frame time and
    frames (numbers are written in their shortest round-trip form).

    Raises
    ------
    ValueError
        If an offset, end site or frame value is not finite (BVH cannot hold it).
    """
    offsets = np.array([j.offset for j in bvh.joints])
    ends = [j.end_site for j in bvh.joints if j.end_site is not None]
    for name, values in (("offsets", offsets), ("end sites", ends), ("frames", bvh.frames)):
        if not np.isfinite(np.asarray(values, dtype=float)).all():
            raise ValueError(f"cannot write non-finite {name} to BVH")
    offset_text = format_rows(offsets)
    out, depth = ["HIERARCHY"], 0
    for opening, j in tree_walk([joint.parent for joint in bvh.joints]):
        joint = bvh.joints[j]
        if opening:
            tab = "\t" * depth
            out += [f"{tab}{'ROOT' if joint.parent < 0 else 'JOINT'} {joint.name}", tab + "{",
                    f"{tab}\tOFFSET {offset_text[j]}",
                    f"{tab}\tCHANNELS {len(joint.channels)} {' '.join(joint.channels)}".rstrip()]
            depth += 1
        else:
            depth -= 1
            tab = "\t" * depth
            if joint.end_site is not None:
                out += [f"{tab}\tEnd Site", tab + "\t{",
                        f"{tab}\t\tOFFSET {format_rows(joint.end_site[None])[0]}", tab + "\t}"]
            out.append(tab + "}")
    out += ["MOTION", f"Frames: {bvh.num_frames}",
            f"Frame Time: {format_rows(np.array([[bvh.frame_time_s]]))[0]}"]
    return "\n".join(out + format_rows(bvh.frames)) + "\n"


def write_bvh(path, bvh: BvhFile) -> None:
    """Write a BVH file atomically (UTF-8, LF line endings): ``path`` never holds a
    half-written file (`solver.files.atomic_write_bytes`)."""
    atomic_write_bytes(path, format_bvh(bvh).encode("utf-8"))

