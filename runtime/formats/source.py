"""Reading a file's bytes or text at the edge: the one place that turns "cannot read it" into
an `InputError` naming the file, for every format module."""

from __future__ import annotations

from pathlib import Path

from solver.errors import InputError


def read_source_bytes(path, what: str = "file") -> bytes:
    """The bytes of ``path``; a missing file, a folder or an unreadable path is an
    `InputError` naming it (``what`` says what was expected, e.g. ``"BVH file"``)."""
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except IsADirectoryError:
        raise InputError(path, f"is a directory, not a {what}") from None
    except (OSError, TypeError, ValueError) as exc:  # ValueError: a NUL byte in the path
        raise InputError(path, f"cannot read the file: {getattr(exc, 'strerror', None) or exc}"
                         ) from None


def decode_text(data: bytes) -> str:
    """UTF-8 (with or without a BOM) where the bytes are valid UTF-8, else latin-1 (which
    accepts any bytes: HDM05 headers hold a latin-1 ``\\xfc``)."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")
