"""Reading a TOML configuration at the edge: decoding with line numbers, and a table reader
that rejects unknown keys and reads typed values, every problem one `InputError` naming the
file and the table. Shared by the constraint file and the marker set. And the writers of TOML
values and keys (`toml_value`, `toml_key`), shared by the files pantomap writes."""

from __future__ import annotations

import difflib
import json
import math
import re
import tomllib

import numpy as np

from runtime.formats.source import read_source_text_bytes
from solver.errors import InputError

_TOML_POSITION = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$")
_TOML_END = re.compile(r"\s*\(at end of document\)\s*$")
_LONG_DIGITS = re.compile(r"[0-9_]{4000,}")


# --- decoding -------------------------------------------------------------------------------------

def read_toml_text(path, what: str) -> str:
    """The text of a TOML file: UTF-8 (a BOM allowed), else one `InputError` naming the file
    and the line of the first bad byte."""
    data = read_source_text_bytes(path, what, "config")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise InputError(path, f"not UTF-8 text (a TOML file must be UTF-8): byte "
                               f"0x{data[exc.start]:02x}", line=line) from None


def decode_toml(text: str, source: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        message = str(exc)
        at = _TOML_POSITION.search(message)
        if at:
            raise InputError(source, f"invalid TOML: {message[:at.start()]} (column {at[2]})",
                             line=int(at[1])) from None
        end = _TOML_END.search(message)
        if end:
            raise InputError(source, f"invalid TOML: {message[:end.start()]} at the end of the "
                                     "file", line=text.count("\n") + 1) from None
        raise InputError(source, f"invalid TOML: {message}") from None
    except RecursionError:
        raise InputError(source, "invalid TOML: arrays or tables nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        long = _LONG_DIGITS.search(text)
        line = text.count("\n", 0, long.start()) + 1 if long else None
        reason = "a number with too many digits" if long else str(exc)[:200]
        raise InputError(source, f"invalid TOML: {reason}", line=line) from None


def describe(value) -> str:
    """A value as the user wrote it, short."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return f"the string {shown!r}"
    if isinstance(value, int):
        if abs(value) >= 10**30:
            return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        try:
            shown = repr(value)
        except ValueError:
            shown = ""
        if shown and len(shown) <= 50:
            return shown.replace("True", "true").replace("False", "false")
        return f"a list of {len(value)} values"
    return f"a {type(value).__name__}"  # TOML dates and times


class TomlTable:
    """One TOML table being read: its label for messages and its values."""

    def __init__(self, source: str, label: str, values: dict, allowed: tuple[str, ...]):
        self.source = source
        self.label = label
        self.values = values
        self.allowed = tuple(allowed)
        for key in values:
            if key not in allowed:
                close = difflib.get_close_matches(key, allowed, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                where = "at the top level" if not label else "in this table"
                shown = key if len(key) <= 40 else key[:37] + "..."
                raise self.error(f"unknown key {shown!r} {where}{hint}; allowed keys: "
                                 f"{', '.join(allowed)}")

    def error(self, message: str) -> InputError:
        return InputError(self.source, f"{self.label}: {message}" if self.label else message)

    def has(self, key: str) -> bool:
        return key in self.values

    def __getitem__(self, key):
        return self.values[key]

    def require(self, key: str, what: str = ""):
        if key not in self.values:
            raise self.error(f"{key} is required{': ' + what if what else ''}")
        return self.values[key]

    # typed getters ------------------------------------------------------------------------
    def integer(self, key: str, value=None) -> int:
        value = self.values[key] if value is None else value
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(f"{key} must be an integer, got {describe(value)}")
        return value

    def number(self, key: str, value=None) -> float:
        value = self.values[key] if value is None else value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(f"{key} must be a number, got {describe(value)}")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise self.error(f"{key} must be a finite number, got {describe(value)}")
        return number

    def positive(self, key: str) -> float:
        number = self.number(key)
        if not number > 0:
            raise self.error(f"{key} must be positive, got {describe(self.values[key])}")
        return number

    def string(self, key: str, value=None) -> str:
        value = self.values[key] if value is None else value
        if not isinstance(value, str) or not value:
            raise self.error(f"{key} must be a non-empty string, got {describe(value)}")
        return value

    def boolean(self, key: str) -> bool:
        value = self.values[key]
        if not isinstance(value, bool):
            raise self.error(f"{key} must be true or false, got {describe(value)}")
        return value

    def vector(self, key: str, size: int, value=None) -> np.ndarray:
        value = self.values[key] if value is None else value
        if not isinstance(value, list) or len(value) != size:
            raise self.error(f"{key} must be a list of {plural(size, 'number')}, got "
                             f"{describe(value)}")
        return np.array([self.number(f"each value of {key}", v) for v in value], dtype=float)

    def rows(self, key: str, size: int, count: int | None, value=None) -> np.ndarray:
        """A list of ``count`` rows (any number >= 1 if None) of ``size`` numbers."""
        value = self.values[key] if value is None else value
        if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
            raise self.error(f"{key} must be a list of rows of {plural(size, 'number')}, got "
                             f"{describe(value)}")
        if count is not None and len(value) != count:
            raise self.error(f"{key} has {plural(len(value), 'row')}, expected {count}")
        out = np.empty((len(value), size))
        for i, row in enumerate(value):
            if len(row) != size:
                raise self.error(f"{key}: row {i + 1} must have {plural(size, 'number')}, got "
                                 f"{describe(row)}")
            out[i] = [self.number(f"each value of {key}", v) for v in row]
        return out

    def index(self, key: str, value, low: int, high: int, what: str = "") -> int:
        """An integer in low .. high (inclusive)."""
        number = self.integer(key, value)
        if not low <= number <= high:
            range_ = f"{low}..{high}" if high >= low else "an empty range"
            raise self.error(f"{key} {describe(number)} is outside {range_}{what}")
        return number


def plural(count: int, word: str) -> str:
    """``1 frame``, ``2 frames``, ``0 entries``."""
    if count == 1:
        return f"1 {word}"
    return f"{count} {word[:-1] + 'ies' if word.endswith('y') else word + 's'}"


def vector_text(v) -> str:
    return ", ".join(f"{x:.3g}" for x in np.asarray(v, dtype=float))


def point_text(name, joint, offset) -> str:
    if np.allclose(offset, 0.0):
        return name(joint)
    return f"{name(joint)} + ({vector_text(offset)}) m"


# --- writing --------------------------------------------------------------------------------------

def toml_value(value) -> str:
    """A TOML value in aniposelib's (python ``toml``) style: ``[ 1.0, 2.0,]``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value):
            raise ValueError(f"cannot write the non-finite number {value}")
        return repr(float(value))
    if isinstance(value, str):
        # JSON's escapes are TOML's; DEL is a control character to TOML only
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return "[ " + "".join(f"{toml_value(v)}, " for v in value).rstrip(" ") + "]"
    raise ValueError(f"cannot write {type(value).__name__} to TOML")


def toml_key(key: str) -> str:
    if key and all(c.isascii() and (c.isalnum() or c in "_-") for c in key):
        return key
    return toml_value(key)
