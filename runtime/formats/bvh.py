"""BVH (Biovision hierarchy) motion files: read, write, and convert to and from `Motion`.

A BVH file has a ``HIERARCHY`` section (a tree of ``ROOT``/``JOINT`` blocks, each with an
``OFFSET``, optional ``CHANNELS`` and optional ``End Site``) and a ``MOTION`` section
(``Frames:``, ``Frame Time:`` and one line of channel values per frame).

`BvhFile` holds a file's content verbatim, in file units and degrees. `motion_from_bvh` and
`bvh_from_motion` convert at the boundary to the project convention (`solver.conventions`):
metres, radians, rotation matrices. BVH rotation channels multiply in the order listed, so
``Zrotation Yrotation Xrotation`` is ``R = Rz @ Ry @ Rx`` (`solver.rotations.matrix_from_euler`
with order ``"ZYX"``). A position channel replaces the matching coordinate of the joint's
OFFSET for that frame, on the root and on any other joint.

Parsing is tolerant of layout (any whitespace and indentation, tabs, CRLF line endings, stray
CRs, keywords in any case) and strict about content: every malformed input raises
`solver.errors.InputError` naming the source and the 1-based line, and no other exception.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from typing import Callable, Iterator, NamedTuple

import numpy as np

from solver.conventions import (METRES_PER_CM, METRES_PER_CMU_ASF_UNIT, METRES_PER_INCH,
                                METRES_PER_MM, UP_AXIS_INDEX)
from runtime.formats.source import decode_text, read_source_text_bytes
from solver.errors import InputError
from solver.limits import MAX_FPS
from solver.files import atomic_write_bytes
from solver.kinematics import forward_kinematics
from solver.rotations import euler_from_matrix, matrix_from_euler
from solver.skeleton import Motion, Skeleton

__all__ = ["BvhJoint", "BvhFile", "parse_bvh", "read_bvh", "format_bvh", "write_bvh",
           "infer_unit_m", "skeleton_from_bvh", "motion_from_bvh", "bvh_from_motion",
           "load_bvh_motion", "CANDIDATE_UNITS_M", "TYPICAL_HEIGHT_M"]

#: The six BVH channel names, keyed by their lower-case spelling (the parser ignores case).
_CHANNELS = {name.lower(): name for name in
             (f"{axis}{kind}" for kind in ("position", "rotation") for axis in "XYZ")}
#: Units a BVH file may be in (metres per file unit), the candidates of `infer_unit_m`.
CANDIDATE_UNITS_M = {"metre": 1.0, "centimetre": METRES_PER_CM, "millimetre": METRES_PER_MM,
                     "inch": METRES_PER_INCH, "CMU ASF unit": METRES_PER_CMU_ASF_UNIT}
#: Rest height of an adult in metres, which `infer_unit_m` matches the skeleton against.
TYPICAL_HEIGHT_M = 1.7
#: Relative distance to a whole number of Hz within which `frame_rate` snaps to it.
_RATE_SNAP = 1e-5
#: Frames of the motion that `infer_unit_m` looks at, at most.
_HEIGHT_SAMPLE_FRAMES = 200

#: A header token: a brace, or a run of anything else that is not whitespace.
_TOKEN_RE = re.compile(r"[{}]|[^\s{}]+")
#: A decimal number as Python's `float` reads it, ASCII digits only (no nan, inf or ``_``).
_NUMBER_RE = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
#: Any character that cannot be part of a frame line of numbers.
_NOT_NUMERIC_RE = re.compile(r"[^0-9eE+\-.\s]")
_FRAMES_RE = re.compile(r"\s*frames\s*:(.*)", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"\s*frame\s+time\s*:(.*)", re.IGNORECASE)
_COUNT_RE = re.compile(r"[0-9]{1,18}")


# --- data types -----------------------------------------------------------------------------

def _frozen_vector(value, what: str) -> np.ndarray:
    """A read-only float copy of a length-3 vector; ValueError otherwise."""
    vector = np.array(value, dtype=float)
    if vector.shape != (3,):
        raise ValueError(f"{what} must have shape (3,), got {vector.shape}")
    vector.setflags(write=False)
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
        unknown = [c for c in channels if c not in _CHANNELS.values()]
        if unknown or len(set(channels)) != len(channels):
            raise ValueError(f"joint {self.name!r}: bad channels {channels}")
        object.__setattr__(self, "parent", int(self.parent))
        object.__setattr__(self, "offset", _frozen_vector(self.offset, "offset"))
        object.__setattr__(self, "channels", channels)
        if self.end_site is not None:
            object.__setattr__(self, "end_site", _frozen_vector(self.end_site, "end_site"))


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
        for _ in _tree_walk([j.parent for j in joints]):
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
        frames.setflags(write=False)
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "frame_time_s", frame_time)
        object.__setattr__(self, "frames", frames)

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


def _tree_walk(parents) -> Iterator[tuple[bool, int]]:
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


class _Columns(NamedTuple):
    """Where one joint's channels sit in a frame row."""

    rot_cols: list[int]    # columns of the rotation channels, in file order
    rot_order: str         # their axes, e.g. "ZYX" (the `matrix_from_euler` order)
    pos_cols: list[int]    # columns of the position channels
    pos_axes: list[int]    # their axes, 0/1/2 for X/Y/Z


def _columns(bvh: BvhFile) -> list[_Columns]:
    """Per joint, the frame columns of its rotation and position channels."""
    layout, start = [], 0
    for joint in bvh.joints:
        rot = [(start + k, c[0]) for k, c in enumerate(joint.channels) if c.endswith("rotation")]
        pos = [(start + k, "XYZ".index(c[0])) for k, c in enumerate(joint.channels)
               if c.endswith("position")]
        layout.append(_Columns([col for col, _ in rot], "".join(axis for _, axis in rot),
                               [col for col, _ in pos], [axis for _, axis in pos]))
        start += len(joint.channels)
    return layout


# --- parsing --------------------------------------------------------------------------------

#: Makes the InputError for a 1-based line of the file being parsed: ``error(line, message)``.
_ErrorAt = Callable[[int, str], InputError]


def _number(token: str | None) -> float | None:
    """The finite float a token spells, or None."""
    if token is None or not _NUMBER_RE.fullmatch(token):
        return None
    value = float(token)
    return value if np.isfinite(value) else None


class _Tokens:
    """Header tokens with their 1-based line numbers, read front to back."""

    def __init__(self, tokens: list[tuple[str, int]], error: _ErrorAt, eof_line: int):
        self.tokens, self.error, self.eof_line, self.pos = tokens, error, eof_line, 0

    def peek(self) -> tuple[str | None, int]:
        """The next token and its line, or ``(None, eof_line)`` at the end."""
        if self.pos < len(self.tokens):
            return self.tokens[self.pos]
        return None, self.eof_line

    def next(self, expected: str) -> tuple[str, int]:
        """Consume the next token; at the end, raise saying what was expected."""
        token, line = self.peek()
        if token is None:
            raise self.error(line, f"unexpected end of file, expected {expected}")
        self.pos += 1
        return token, line

    def expect(self, word: str, context: str) -> int:
        """Consume a token equal to ``word`` (any case) and return its line."""
        token, line = self.next(f"{word!r} {context}")
        if token.upper() != word.upper():
            raise self.error(line, f"expected {word!r} {context}, got {token!r}")
        return line

    def rest_of_line(self, line: int) -> list[str]:
        """Consume the tokens left on ``line`` up to (not including) a brace."""
        words = []
        while self.pos < len(self.tokens) and self.tokens[self.pos][1] == line \
                and self.tokens[self.pos][0] not in ("{", "}"):
            words.append(self.tokens[self.pos][0])
            self.pos += 1
        return words


def _tokenize_header(lines: list[str]) -> list[tuple[str, int]]:
    """``(token, 1-based line)`` of the lines up to and including the first line that starts
    with ``MOTION`` (all lines if none does)."""
    tokens: list[tuple[str, int]] = []
    for number, text in enumerate(lines, 1):
        words = _TOKEN_RE.findall(text)
        tokens.extend((w, number) for w in words)
        if words and words[0].upper() == "MOTION":
            break
    return tokens


class _Draft:
    """A joint being parsed."""

    def __init__(self, name: str, parent: int, index: int, line: int):
        self.name, self.parent, self.index, self.line = name, parent, index, line
        self.offset: np.ndarray | None = None
        self.channels: tuple[str, ...] = ()
        self.channels_line: int | None = None
        self.end_site: np.ndarray | None = None


def _take_numbers(toks: _Tokens, count: int, keyword: str, line: int) -> np.ndarray:
    """``count`` finite numbers after ``keyword`` (at ``line``); errors name that line."""
    values, words = [], []
    for _ in range(count):
        token, _ = toks.peek()
        value = _number(token)
        if value is None:
            got = " ".join(words + ([token] if token is not None else ["end of file"]))
            raise toks.error(line, f"expected {count} numbers after {keyword}, got {got!r}")
        toks.pos += 1
        values.append(value)
        words.append(token)
    return np.array(values)


def _take_channels(toks: _Tokens, line: int) -> tuple[str, ...]:
    """The count and names after ``CHANNELS`` (at ``line``)."""
    token, _ = toks.next("a channel count after CHANNELS")
    if not _COUNT_RE.fullmatch(token) or int(token) > 6:
        raise toks.error(line, f"expected a channel count from 0 to 6 after CHANNELS, "
                               f"got {token!r}")
    count, names = int(token), []
    for _ in range(count):
        token, _ = toks.peek()
        name = _CHANNELS.get(token.lower()) if token is not None else None
        if name is None:
            raise toks.error(line, f"CHANNELS {count} is followed by {len(names)} channel "
                                   f"names, then {token or 'end of file'!r}")
        if name in names:
            raise toks.error(line, f"channel {name} is listed twice")
        toks.pos += 1
        names.append(name)
    return tuple(names)


def _open_joint(toks: _Tokens, drafts: dict[str, _Draft], parent: int, keyword: str,
                line: int) -> _Draft:
    """Read a joint's name and its ``{``; add its draft to ``drafts`` (by name, in file
    order) and return it."""
    words = toks.rest_of_line(line)
    if not words:
        raise toks.error(line, f"{keyword} needs a joint name")
    name = " ".join(words)
    first = drafts.get(name)
    if first is not None:
        raise toks.error(line, f"duplicate joint name {name!r} (first at line {first.line})")
    toks.expect("{", f"after {keyword} {name}")
    drafts[name] = draft = _Draft(name, parent, len(drafts), line)
    return draft


def _end_site(toks: _Tokens) -> np.ndarray:
    """The ``Site { OFFSET x y z }`` after an ``End``."""
    toks.expect("Site", "after End")
    toks.expect("{", "after End Site")
    offset = _take_numbers(toks, 3, "OFFSET", toks.expect("OFFSET", "in End Site"))
    toks.expect("}", "closing End Site")
    return offset


def _parse_hierarchy(toks: _Tokens) -> tuple[list[BvhJoint], int]:
    """``HIERARCHY ROOT ... MOTION``: the joints in file order and the line of MOTION, which
    must be the last header token."""
    toks.expect("HIERARCHY", "at the start of the file")
    token, line = toks.next("ROOT")
    if token.upper() != "ROOT":
        raise toks.error(line, f"expected ROOT after HIERARCHY, got {token!r}")
    drafts: dict[str, _Draft] = {}
    stack = [_open_joint(toks, drafts, -1, "ROOT", line)]
    while stack:
        draft = stack[-1]
        token, line = toks.next(f"'}}' closing joint {draft.name!r} (line {draft.line})")
        key = token.upper()
        if key == "OFFSET":
            if draft.offset is not None:
                raise toks.error(line, f"second OFFSET in joint {draft.name!r}")
            draft.offset = _take_numbers(toks, 3, "OFFSET", line)
        elif key == "CHANNELS":
            if draft.channels_line is not None:
                raise toks.error(line, f"second CHANNELS in joint {draft.name!r}")
            draft.channels, draft.channels_line = _take_channels(toks, line), line
        elif key == "JOINT":
            stack.append(_open_joint(toks, drafts, draft.index, "JOINT", line))
        elif key == "END":
            if draft.end_site is not None:
                raise toks.error(line, f"second End Site in joint {draft.name!r}")
            draft.end_site = _end_site(toks)
        elif key == "}":
            if draft.offset is None:
                raise toks.error(line, f"joint {draft.name!r} (line {draft.line}) has no OFFSET")
            stack.pop()
        elif key in ("MOTION", "ROOT"):
            raise toks.error(line, f"{token} before the block of joint {draft.name!r} "
                                   f"(line {draft.line}) is closed: missing '}}'")
        elif token.lower() in _CHANNELS:
            raise toks.error(line, f"channel name {token!r} outside a CHANNELS list (more "
                                   "names than the CHANNELS count?)")
        else:
            raise toks.error(line, f"unknown keyword {token!r} in joint {draft.name!r}")
    token, line = toks.next("MOTION after the hierarchy")
    if token.upper() == "ROOT":
        raise toks.error(line, "more than one ROOT: only one skeleton per file is supported")
    if token.upper() != "MOTION":
        raise toks.error(line, f"expected MOTION after the hierarchy, got {token!r}")
    token, _ = toks.peek()
    if token is not None:
        raise toks.error(line, f"unexpected {token!r} after MOTION")
    return [BvhJoint(d.name, d.parent, d.offset, d.channels, d.end_site)
            for d in drafts.values()], line


def _header_value(lines: list[str], start: int, pattern: re.Pattern, label: str,
                  err: _ErrorAt) -> tuple[str, int]:
    """The value after ``label`` on the next non-blank line from ``start`` (0-based).

    Returns the stripped value text and the 0-based index of that line.
    """
    i = start
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i == len(lines):
        raise err(i, f"unexpected end of file, expected '{label} <value>'")
    match = pattern.fullmatch(lines[i])
    if match is None:
        raise err(i + 1, f"expected '{label} <value>', got {lines[i].strip()!r}")
    return match.group(1).strip(), i


def _parse_motion_header(lines: list[str], start: int,
                         err: _ErrorAt) -> tuple[int, float, int, int]:
    """``Frames:`` and ``Frame Time:`` after the MOTION line.

    Returns the declared frame count, the frame time (s), the 0-based index of the first frame
    line and the 1-based line of ``Frames:``.
    """
    count_text, i = _header_value(lines, start, _FRAMES_RE, "Frames:", err)
    if not _COUNT_RE.fullmatch(count_text):
        raise err(i + 1, f"expected a whole number of frames after 'Frames:', got {count_text!r}")
    time_text, k = _header_value(lines, i + 1, _FRAME_TIME_RE, "Frame Time:", err)
    frame_time = _number(time_text)
    if frame_time is None or frame_time <= 0.0:
        raise err(k + 1, f"expected a positive number of seconds after 'Frame Time:', "
                         f"got {time_text!r}")
    if not 1.0 / MAX_FPS <= frame_time <= MAX_FRAME_TIME_S:
        raise err(k + 1, f"'Frame Time: {time_text}' is {1.0 / frame_time:.3g} frames per "
                         f"second; a recording runs at 1/{MAX_FRAME_TIME_S:g} to "
                         f"{MAX_FPS:g}")
    return int(count_text), frame_time, k + 1, i + 1


def _parse_frames(lines: list[str], start: int, num_frames: int, num_channels: int,
                  frames_line: int, err: _ErrorAt) -> np.ndarray:
    """The frame lines from ``lines[start]`` on (blank lines skipped) as a (T, C) array.

    The fast path converts everything with numpy; only if that fails does a token-by-token
    scan run, to report the first bad value with its line.
    """
    count = 0                        # frame lines, checked one at a time, none kept
    for number in range(start, len(lines)):
        width = len(lines[number].split())
        if not width:
            continue
        if count == num_frames:
            raise err(number + 1, f"more frame lines than the {num_frames} declared by "
                                  f"'Frames:' at line {frames_line}")
        if width != num_channels:
            raise err(number + 1, f"frame {count} has {width} values, the hierarchy declares "
                                  f"{num_channels} channels")
        count += 1
    if num_channels == 0 and not count:
        return np.zeros((num_frames, 0))  # the frame lines are blank
    if count < num_frames:
        raise err(frames_line, f"'Frames: {num_frames}' but only {count} frame lines "
                               "follow (truncated file?)")
    block = "\n".join(lines[start:])
    values = None
    if not _NOT_NUMERIC_RE.search(block):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                flat = np.fromstring(block, dtype=float, sep=" ")
        except ValueError:                              # a token numpy cannot read: below
            flat = np.zeros(0)
        if flat.size == num_frames * num_channels and np.isfinite(flat).all():
            values = flat.reshape(num_frames, num_channels)
    del block
    if values is None:
        values = np.empty((num_frames, num_channels))
        k = 0
        for number in range(start, len(lines)):
            words = lines[number].split()
            if not words:
                continue
            for c, word in enumerate(words):
                value = _number(word)
                if value is None:
                    raise err(number + 1, f"frame {k}, value {c + 1}: expected a finite "
                                          f"number, got {word!r}")
                values[k, c] = value
            k += 1
    return values


def _split_lines(text: str) -> list[str]:
    """Lines of a text, ``lines[k]`` being line k + 1. CRLF and LF end lines; a lone CR is
    whitespace, unless the text has no LF at all (an old Mac file), where CR ends lines."""
    text = text.removeprefix("\ufeff").replace("\r\n", "\n")
    if "\n" not in text:
        text = text.replace("\r", "\n")
    lines = text.split("\n")
    if len(lines) > 1 and not lines[-1]:
        lines.pop()  # the text ends with a line break, not with an empty last line
    return lines


#: The longest frame time a BVH may give, seconds: one frame a minute.
MAX_FRAME_TIME_S = 60.0


def parse_bvh(text: str, source: str = "<string>") -> BvhFile:
    """Parse the text of a BVH file.

    Parameters
    ----------
    text : str
        The whole file.
    source : str
        What to call it in error messages (usually the path).

    Returns
    -------
    BvhFile
        ``frames`` is (T, C) with T the ``Frames:`` count (possibly 0).

    Raises
    ------
    solver.errors.InputError
        For any malformed input, naming ``source`` and the 1-based line. Nothing else.
    """
    lines = _split_lines(text)

    def err(line: int, message: str) -> InputError:
        return InputError(source, message, line=line)

    if not text.strip():
        raise err(1, "empty file, expected a BVH HIERARCHY")
    joints, motion_line = _parse_hierarchy(_Tokens(_tokenize_header(lines), err, len(lines)))
    num_frames, frame_time, start, frames_line = _parse_motion_header(lines, motion_line, err)
    num_channels = sum(len(j.channels) for j in joints)
    frames = _parse_frames(lines, start, num_frames, num_channels, frames_line, err)
    return BvhFile(tuple(joints), frame_time, frames)


def read_bvh(path) -> BvhFile:
    """Read and parse a BVH file.

    Parameters
    ----------
    path : str or os.PathLike

    Raises
    ------
    solver.errors.InputError
        If the file cannot be read or is malformed (see `parse_bvh`).
    """
    text = decode_text(read_source_text_bytes(path, "BVH file"))      # the bytes freed
    return parse_bvh(text, str(path))


# --- writing --------------------------------------------------------------------------------

def _format_rows(values: np.ndarray) -> list[str]:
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
    offset_text = _format_rows(offsets)
    out, depth = ["HIERARCHY"], 0
    for opening, j in _tree_walk([joint.parent for joint in bvh.joints]):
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
                        f"{tab}\t\tOFFSET {_format_rows(joint.end_site[None])[0]}", tab + "\t}"]
            out.append(tab + "}")
    out += ["MOTION", f"Frames: {bvh.num_frames}",
            f"Frame Time: {_format_rows(np.array([[bvh.frame_time_s]]))[0]}"]
    return "\n".join(out + _format_rows(bvh.frames)) + "\n"


def write_bvh(path, bvh: BvhFile) -> None:
    """Write a BVH file atomically (UTF-8, LF line endings): ``path`` never holds a
    half-written file (`solver.files.atomic_write_bytes`)."""
    atomic_write_bytes(path, format_bvh(bvh).encode("utf-8"))


# --- conversion to and from Motion ---------------------------------------------------------

def _height(bvh: BvhFile) -> float:
    """How tall the skeleton stands, in file units: the largest extent along world up of the
    joints and end sites, over the rest pose and up to `_HEIGHT_SAMPLE_FRAMES` evenly spaced
    frames.

    The rest pose has identity rotations and every joint at its OFFSET.
    """
    picks = np.linspace(0, bvh.num_frames - 1, min(bvh.num_frames, _HEIGHT_SAMPLE_FRAMES))
    sample = motion_from_bvh(BvhFile(bvh.joints, bvh.frame_time_s,
                                     bvh.frames[np.unique(picks.round().astype(int))]), 1.0)
    offsets = np.array([j.offset for j in bvh.joints])
    rot = np.concatenate([np.broadcast_to(np.eye(3), (1, len(offsets), 3, 3)), sample.rot_local])
    pos = np.concatenate([offsets[None], sample.pos_local_m])
    rot_world, pos_world = forward_kinematics(bvh.parents, rot, pos)
    ends = [pos_world[:, k] + rot_world[:, k] @ j.end_site
            for k, j in enumerate(bvh.joints) if j.end_site is not None]
    points = np.concatenate([pos_world, np.reshape(np.stack(ends, axis=1) if ends else [],
                                                   (len(pos), -1, 3))], axis=1)
    return float(np.ptp(points[..., UP_AXIS_INDEX], axis=1).max())


def infer_unit_m(bvh: BvhFile) -> float:
    """Guess the file's length unit, in metres per file unit (BVH does not state one).

    Rule: take the skeleton's height H in file units, the largest extent along world Y of its
    joints and end sites (`solver.kinematics.forward_kinematics`) over two kinds of pose:

    * the rest pose (identity rotations, every joint at its OFFSET), and
    * up to 200 evenly spaced frames of the motion itself (position channels included).

    Return the candidate unit u of `CANDIDATE_UNITS_M` (metre, cm, mm, inch, CMU ASF unit)
    whose height ``H * u`` is nearest `TYPICAL_HEIGHT_M` (1.7 m) in log ratio, i.e. minimising
    ``|log(H * u / 1.7)|``. A skeleton of zero height gives 1.0 (metres).

    The animated frames are needed because not every rest pose stands upright: the Bandai
    skeleton's bones point along X at rest, so its rest Y extent is only ~100 cm (which alone
    would choose inches), while it stands 125-174 cm tall in its frames. The cmu31 BVHs
    (rest height ~26-31 units, up to ~34 in motion) come out in CMU ASF units (0.0564 m),
    the Bandai BVHs in centimetres.
    """
    height = _height(bvh)
    if not height > 0.0:
        return 1.0
    units = np.array(list(CANDIDATE_UNITS_M.values()))
    return float(units[np.argmin(np.abs(np.log(height * units / TYPICAL_HEIGHT_M)))])


def _check_unit(unit_m: float) -> float:
    unit_m = float(unit_m)
    if not (np.isfinite(unit_m) and unit_m > 0.0):
        raise ValueError(f"unit_m must be a positive number of metres, got {unit_m}")
    return unit_m


def frame_rate(frame_time_s: float) -> float:
    """Frames per second of a BVH ``Frame Time``. Files round the frame time (0.0083333 for
    120 Hz gives 120.0005 Hz), so a rate within `_RATE_SNAP` (relative) of a whole number is
    taken as that whole number."""
    fps = 1.0 / frame_time_s
    whole = round(fps)
    return float(whole) if whole > 0 and abs(fps - whole) <= _RATE_SNAP * fps else fps


def skeleton_from_bvh(bvh: BvhFile, unit_m: float) -> Skeleton:
    """The rest skeleton: ``offsets_m = OFFSET * unit_m``, ``end_sites_m = End Site * unit_m``
    (NaN rows for joints without one). unit_m: metres per file unit."""
    unit_m = _check_unit(unit_m)
    ends = np.array([np.full(3, np.nan) if j.end_site is None else j.end_site
                     for j in bvh.joints])
    offsets = np.array([j.offset for j in bvh.joints])
    return Skeleton(bvh.names, bvh.parents, offsets * unit_m, ends * unit_m)


def motion_from_bvh(bvh: BvhFile, unit_m: float | None = None) -> Motion:
    """Convert a BVH file's frames to a `Motion` in metres and radians.

    Parameters
    ----------
    bvh : BvhFile
    unit_m : float or None
        Metres per file unit; None uses `infer_unit_m`.

    Returns
    -------
    Motion
        ``rot_local`` (T, J, 3, 3): each joint's rotation channels multiplied in file order
        (identity for a joint without any). ``pos_local_m`` (T, J, 3): the joint's OFFSET with
        the coordinates that have a position channel replaced by that channel's value, times
        ``unit_m`` (for the root this is its world position). fps: `frame_rate`.
    """
    unit_m = infer_unit_m(bvh) if unit_m is None else _check_unit(unit_m)
    skeleton = skeleton_from_bvh(bvh, unit_m)
    angles = np.radians(bvh.frames)
    num_frames, num_joints = bvh.num_frames, len(bvh.joints)
    rot = np.empty((num_frames, num_joints, 3, 3))
    pos = np.empty((num_frames, num_joints, 3))
    for j, (joint, cols) in enumerate(zip(bvh.joints, _columns(bvh))):
        rot[:, j] = matrix_from_euler(angles[:, cols.rot_cols], cols.rot_order)
        pos[:, j] = joint.offset
        pos[:, j, cols.pos_axes] = bvh.frames[:, cols.pos_cols]
    return Motion(skeleton, rot, pos * unit_m, frame_rate(bvh.frame_time_s))


def bvh_from_motion(motion: Motion, template: BvhFile, unit_m: float) -> BvhFile:
    """Write a `Motion` as BVH frames on a template's joints.

    The result has the template's joints (names, OFFSETs, channel order, end sites). For each
    joint, its rotation channels get the Euler angles (degrees) of ``motion.rot_local`` in the
    template's channel order (`solver.rotations.euler_from_matrix`), and its position channels
    get ``motion.pos_local_m / unit_m``. What the template has no channel for is not written:
    a joint without rotation channels keeps the identity, and a coordinate without a position
    channel keeps the template's OFFSET. The frame time is ``1 / motion.fps`` (the template's
    own value when that gives the same fps).

    Parameters
    ----------
    motion : Motion
        Its skeleton's joint names and parents must equal the template's.
    template : BvhFile
    unit_m : float
        Metres per file unit of the output.

    Raises
    ------
    ValueError
        If the joints differ from the template's, or a joint has 1 or 2 rotation channels
        (writing needs 0 or 3 distinct axes).
    """
    unit_m = _check_unit(unit_m)
    if motion.skeleton.names != template.names:
        raise ValueError(f"the motion's joints {motion.skeleton.names} differ from the BVH "
                         f"template's {template.names}")
    if not np.array_equal(motion.skeleton.parents, template.parents):
        raise ValueError("motion and BVH template have the same joint names but different "
                         "parents")
    frames = np.empty((motion.num_frames, template.num_channels))
    for j, (joint, cols) in enumerate(zip(template.joints, _columns(template))):
        if len(cols.rot_cols) in (1, 2):
            raise ValueError(f"joint {joint.name!r} has {len(cols.rot_cols)} rotation "
                             "channels: writing BVH supports joints with 0 or 3")
        if cols.rot_cols:
            with warnings.catch_warnings():
                # SciPy warns at gimbal lock; the angles it returns still give the matrix.
                warnings.filterwarnings("ignore", message="Gimbal lock detected")
                angles = euler_from_matrix(motion.rot_local[:, j], cols.rot_order)
            frames[:, cols.rot_cols] = np.degrees(angles)
        frames[:, cols.pos_cols] = motion.pos_local_m[:, j, cols.pos_axes] / unit_m
    same_rate = motion.fps == frame_rate(template.frame_time_s)
    return BvhFile(template.joints, template.frame_time_s if same_rate else 1.0 / motion.fps,
                   frames)


def load_bvh_motion(path, unit_m: float | None = None) -> tuple[Motion, BvhFile, float]:
    """Read a BVH file and convert it: returns the motion, the raw file and the unit used
    (metres per file unit; `infer_unit_m` when ``unit_m`` is None)."""
    bvh = read_bvh(path)
    unit_m = infer_unit_m(bvh) if unit_m is None else _check_unit(unit_m)
    return motion_from_bvh(bvh, unit_m), bvh, unit_m
