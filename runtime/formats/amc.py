"""Acclaim AMC motion files (`read_amc`), for an ASF skeleton, in the file's own numbers."""

from __future__ import annotations

import numpy as np

from runtime.formats.asf_amc_text import (AmcMotion, AsfSkeleton, asf_number, last_line,
                                          parse_lines, read_latin1_text)
from solver.errors import InputError

__all__ = ["read_amc"]

_MAX_FRAME_NUMBER = 2 ** 62


def read_amc(path, asf: AsfSkeleton) -> AmcMotion:
    """Parse an AMC motion file for the given skeleton. Raises InputError (file and line) on
    any malformed input: unknown bones, wrong value counts, non-numbers, frames out of
    sequence, bones missing from a frame, no frames."""
    text, source = read_latin1_text(path)
    return parse_lines(text, lambda lines: _parse_amc(lines, source, asf))


def _parse_amc(lines: list[str], source: str, asf: AsfSkeleton) -> AmcMotion:
    ndof = {"root": len(asf.root_order)}
    ndof.update((b.name, len(b.dofs)) for b in asf.bones)
    lookup = {n: n for n in ndof}
    lower: dict[str, str | None] = {}
    for n in ndof:                          # case-insensitive fallback where unambiguous
        lower[n.lower()] = None if n.lower() in lower else n
    expected = {n for n, k in ndof.items() if k}
    tokens_of: dict[str, list[str]] = {n: [] for n in expected}
    lines_of: dict[str, list[int]] = {n: [] for n in expected}
    frame_numbers: list[int] = []
    frame_line = 0
    seen: set[str] = set()
    angle_unit = None

    def close_frame():
        if len(seen) != len(expected):
            missing = [n for n in ndof if n in expected and n not in seen]
            raise InputError(source, f"frame {frame_numbers[-1]} has no line for "
                             f"{', '.join(missing)}", line=frame_line)

    for lineno, raw in enumerate(lines, 1):
        if "#" in raw:
            raw = raw.split("#", 1)[0]
        tokens = raw.split()
        if not tokens:
            continue
        head = tokens[0]
        if head[0] == ":":
            if frame_numbers:
                raise InputError(source, f"header line {head!r} after the first frame",
                                 line=lineno)
            keyword = head.upper()
            if keyword == ":DEGREES":
                angle_unit = "deg"
            elif keyword == ":RADIANS":
                angle_unit = "rad"
            continue                        # :FULLY-SPECIFIED and others
        if len(tokens) == 1 and head.isascii() and head.isdigit():
            if frame_numbers:
                close_frame()
            number = int(head)
            if number >= _MAX_FRAME_NUMBER:
                raise InputError(source, f"frame number {head} is too large", line=lineno)
            if frame_numbers and number != frame_numbers[-1] + 1:
                raise InputError(source, f"frame number {number} out of sequence: expected "
                                 f"{frame_numbers[-1] + 1}", line=lineno)
            frame_numbers.append(number)
            frame_line = lineno
            seen = set()
            continue
        name = lookup.get(head) or lower.get(head.lower())
        if name is None:
            raise InputError(source, f"unknown bone {head!r} (not in {asf.source})",
                             line=lineno)
        if not frame_numbers:
            raise InputError(source, f"bone line {head!r} before the first frame number",
                             line=lineno)
        count = ndof[name]
        if len(tokens) - 1 != count:
            raise InputError(source, f"{name}: expected {count} values, got "
                             f"{len(tokens) - 1}", line=lineno)
        if not count:
            continue                        # a bone without dofs, written empty
        if name in seen:
            raise InputError(source, f"{name} appears twice in frame {frame_numbers[-1]}",
                             line=lineno)
        seen.add(name)
        values = tokens[1:]
        if "_" in raw and any("_" in v for v in values):
            bad = next(v for v in values if "_" in v)
            raise InputError(source, f"{name}: expected a number, got {bad!r}", line=lineno)
        tokens_of[name].extend(values)
        lines_of[name].append(lineno)

    if not frame_numbers:
        raise InputError(source, "no frames", line=last_line(lines))
    close_frame()

    arrays = {}
    errors: list[InputError] = []
    for name in (n for n in ndof if n in expected):
        flat = tokens_of[name]
        try:
            arr = np.array(flat, dtype=float)
        except ValueError:
            arr = None
        if arr is None or not np.all(np.isfinite(arr)):
            try:                            # find the offending line
                arr = np.array([asf_number(token, source, lines_of[name][i // ndof[name]], name)
                                for i, token in enumerate(flat)])
            except InputError as exc:
                errors.append(exc)
                continue
        arr = arr.reshape(len(frame_numbers), ndof[name])
        arr.setflags(write=False)
        arrays[name] = arr
    if errors:
        raise min(errors, key=lambda e: e.line)
    frames = np.array(frame_numbers, dtype=np.int64)
    frames.setflags(write=False)
    return AmcMotion(frame_numbers=frames, values=arrays, angle_unit=angle_unit,
                     source=source)

