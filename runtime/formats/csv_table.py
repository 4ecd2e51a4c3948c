"""The CSV machinery both facial marker layouts share (`runtime.formats.marker_csv`): reading
the text, its non-blank lines, their cells and numbers, a table of numeric rows, frame numbers
and marker columns, each problem one `solver.errors.InputError` naming the file and its line.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass

import numpy as np

from runtime.formats.source import decode_text, read_source_text_bytes
from solver.errors import InputError

#: A decimal number as Python's `float` reads it (no nan, inf or ``_``).
NUMBER_RE = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z")
#: Cells that mean a missing value (lower case).
MISSING = frozenset({"", "na", "nan"})
AXES = "xyz"
#: Frame numbers above this are refused (beyond it float64 cannot tell n from n + 1).
MAX_FRAME_NUMBER = 1e15


def csv_source(path) -> str:
    try:
        return os.fspath(path)
    except TypeError:
        raise InputError(repr(path), "not a file path") from None


def guarded(source: str, what: str, run):
    """The contract: InputError passes, any other exception becomes one."""
    try:
        return run()
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - nothing but InputError may escape
        raise InputError(source, f"could not read {what} ({type(exc).__name__}: {exc})"
                         ) from exc


def read_csv_text(source: str) -> str:
    return decode_text(read_source_text_bytes(source, "CSV file"))


@dataclass(frozen=True)
class CsvLines:
    """The non-blank lines of a file with their 1-based line numbers; ``rows[0]`` is the
    header. ``end_line`` is the line after the last one (for "no data" messages)."""

    sep: str
    rows: list[tuple[int, str]]
    end_line: int


def csv_lines(source: str, text: str) -> CsvLines:
    text = text.removeprefix("\ufeff").replace("\r\n", "\n")
    if "\n" not in text:
        text = text.replace("\r", "\n")
    raw = text.split("\n")
    if len(raw) > 1 and not raw[-1]:
        raw.pop()
    rows = [(k + 1, line) for k, line in enumerate(raw) if line.strip()]
    if not rows:
        raise InputError(source, "empty file, expected a CSV header", line=1)
    header = rows[0][1]
    sep = ";" if ";" in header else ","
    return CsvLines(sep, rows, len(raw) + 1)


def csv_fields(line: str, sep: str) -> list[str]:
    out = []
    for field in line.split(sep):
        field = field.strip()
        if len(field) >= 2 and field[0] == '"' and field[-1] == '"':
            field = field[1:-1].strip()
        out.append(field)
    return out


def csv_number(field: str) -> float:
    """A cell as a float, NaN for missing; ValueError for anything else."""
    lower = field.lower()
    if lower in MISSING:
        return math.nan
    if lower.lstrip("+-") in ("inf", "infinity") and len(lower) - len(lower.lstrip("+-")) <= 1:
        return float(lower)  # +-inf: reported as not finite by the caller
    if not NUMBER_RE.match(field):
        raise ValueError(field)
    return float(field)


def numeric_table(source: str, lines: CsvLines, layout: str, numeric: list[bool]) -> tuple[
        np.ndarray, list[list[str]], list[int]]:
    """Parse the data rows: a (T, C) float array (NaN where missing; text columns NaN), the
    text cells of the non-numeric columns per row, and each row's line number."""
    width = len(numeric)
    text_cols = [c for c, is_num in enumerate(numeric) if not is_num]
    values: list[list[float]] = []
    texts: list[list[str]] = []
    line_numbers: list[int] = []
    for line_no, line in lines.rows[1:]:
        cells = csv_fields(line, lines.sep)
        if len(cells) != width:
            raise InputError(source, f"{layout} CSV: {len(cells)} fields, the header has "
                                     f"{width}", line=line_no)
        row = []
        for c, cell in enumerate(cells):
            if not numeric[c]:
                row.append(math.nan)
                continue
            try:
                value = csv_number(cell)
            except ValueError:
                raise InputError(source, f"{layout} CSV: column {c + 1} is {cell[:40]!r}, "
                                         "expected a number, NA or an empty cell",
                                 line=line_no) from None
            if math.isinf(value):
                raise InputError(source, f"{layout} CSV: column {c + 1} is {cell[:40]!r}, "
                                         "not a finite number", line=line_no)
            row.append(value)
        values.append(row)
        texts.append([cells[c] for c in text_cols])
        line_numbers.append(line_no)
    if not values:
        raise InputError(source, f"{layout} CSV: no frames after the header",
                         line=lines.end_line)
    return np.array(values, dtype=np.float64).reshape(len(values), width), texts, line_numbers


def check_frame_numbers(source: str, layout: str, column: np.ndarray, line_numbers: list[int],
                        step_one: bool) -> None:
    """Frame numbers: integers, increasing (by exactly 1 if ``step_one``)."""
    for k, value in enumerate(column.tolist()):
        if math.isnan(value):
            raise InputError(source, f"{layout} CSV: the frame number is missing",
                             line=line_numbers[k])
        if value != math.floor(value) or abs(value) > MAX_FRAME_NUMBER:
            raise InputError(source, f"{layout} CSV: frame number {value:g} is not an integer "
                                     f"of at most {MAX_FRAME_NUMBER:.0e}", line=line_numbers[k])
        if k and step_one and value != column[k - 1] + 1:
            raise InputError(source, f"{layout} CSV: frame {value:g} follows frame "
                                     f"{column[k - 1]:g}; frame numbers must increase by 1",
                             line=line_numbers[k])
        if k and not step_one and value <= column[k - 1]:
            raise InputError(source, f"{layout} CSV: frame {value:g} follows frame "
                                     f"{column[k - 1]:g}; frame numbers must increase",
                             line=line_numbers[k])


def marker_columns(source: str, layout: str, header_line: int,
                   columns: list[tuple[int, str, str]]) -> tuple[list[str], np.ndarray]:
    """Group (column index, marker name, axis) into markers in order of first appearance:
    the names and an (M, 3) array of column indices."""
    names: list[str] = []
    index: dict[str, dict[str, int]] = {}
    for col, name, axis in columns:
        axes = index.get(name)
        if axes is None:
            axes = index[name] = {}
            names.append(name)
        if axis in axes:
            raise InputError(source, f"{layout} CSV: duplicate marker {name!r}: two {axis} "
                                     f"columns ({axes[axis] + 1} and {col + 1})",
                             line=header_line)
        axes[axis] = col
    for name in names:
        missing = [a for a in AXES if a not in index[name]]
        if missing:
            raise InputError(source, f"{layout} CSV: marker {name!r} has no "
                                     f"{'/'.join(missing)} column", line=header_line)
    if not names:
        raise InputError(source, f"{layout} CSV: no marker columns in the header",
                         line=header_line)
    return names, np.array([[index[n][a] for a in AXES] for n in names], dtype=np.intp)


def scaled_to_metres(source: str, layout: str, xyz: np.ndarray, unit_m: float,
                     line_numbers: list[int]) -> np.ndarray:
    """File coordinates times the unit; InputError for values that overflow to infinity."""
    with np.errstate(over="ignore"):
        out = xyz * unit_m
    bad = np.nonzero(np.isinf(out).any(axis=(1, 2)))[0]
    if bad.size:
        raise InputError(source, f"{layout} CSV: a coordinate is too large to convert to "
                                 "metres", line=line_numbers[bad[0]])
    return out


def positive_argument(source: str, layout: str, name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, bool) or not (math.isfinite(v) and v > 0):
        raise InputError(source, f"{layout} CSV: {name} must be a positive number, "
                                 f"got {value!r}")
    return v
