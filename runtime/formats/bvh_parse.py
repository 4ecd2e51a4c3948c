"""Reading BVH text into a `runtime.formats.bvh_file.BvhFile`.

Parsing is tolerant of layout (any whitespace and indentation, tabs, CRLF line endings, stray
CRs, keywords in any case) and strict about content: every malformed input raises
`solver.errors.InputError` naming the source and the 1-based line, and no other exception.
"""

from __future__ import annotations

import re
import warnings
from typing import Callable

import numpy as np

from runtime.formats.bvh_file import CHANNELS, BvhFile, BvhJoint
from runtime.formats.source import decode_text, read_source_text_bytes
from solver.errors import InputError
from solver.limits import MAX_FPS

__all__ = ["parse_bvh", "read_bvh", "MAX_FRAME_TIME_S"]

#: A header token: a brace, or a run of anything else that is not whitespace.
_TOKEN_RE = re.compile(r"[{}]|[^\s{}]+")
#: A decimal number as Python's `float` reads it, ASCII digits only (no nan, inf or ``_``).
_NUMBER_RE = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
#: Any character that cannot be part of a frame line of numbers.
_NOT_NUMERIC_RE = re.compile(r"[^0-9eE+\-.\s]")
_FRAMES_RE = re.compile(r"\s*frames\s*:(.*)", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"\s*frame\s+time\s*:(.*)", re.IGNORECASE)
_COUNT_RE = re.compile(r"[0-9]{1,18}")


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
        name = CHANNELS.get(token.lower()) if token is not None else None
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
        elif token.lower() in CHANNELS:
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

