"""Reading a file's bytes or text at the edge: the one place that turns "cannot read it" into
an `InputError` naming the file, for every format module.

Reads are bounded: only a regular file is read (``/dev/zero``, a FIFO or a terminal would
never end), never one larger than its kind can be (`MAX_BYTES`), and a text file holding a
NUL byte (a sparse or binary file) is refused at once, before it is decoded and split.
"""

from __future__ import annotations

import os
import stat

from solver.errors import InputError

#: The largest file of each kind read, bytes: far beyond any real one (a CMU BVH of a
#: minute at 120 fps is 6 MB, a marker set or servo map a few kB), and small enough that
#: parsing one stays within a gigabyte of memory.
MAX_BYTES = {"text": 200 * 2 ** 20, "config": 16 * 2 ** 20, "binary": 512 * 2 ** 20}


def read_source_bytes(path, what: str = "file", kind: str = "binary") -> bytes:
    """The bytes of ``path``; a missing file, a folder, a file that is not a regular file
    or larger than ``kind``'s `MAX_BYTES`, or an unreadable path is an `InputError` naming
    it (``what`` says what was expected, e.g. ``"BVH file"``)."""
    limit = MAX_BYTES[kind]
    try:
        with open(path, "rb") as f:
            info = os.fstat(f.fileno())
            if stat.S_ISDIR(info.st_mode):
                raise IsADirectoryError
            if not stat.S_ISREG(info.st_mode):
                raise InputError(path, f"is not a regular file (a device or a pipe), not a "
                                       f"{what}")
            if info.st_size > limit:
                raise InputError(path, f"is {info.st_size / 2 ** 20:.0f} MB, larger than any "
                                       f"{what} ({limit / 2 ** 20:.0f} MB at most)")
            data = f.read(limit + 1)
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except IsADirectoryError:
        raise InputError(path, f"is a directory, not a {what}") from None
    except (OSError, TypeError, ValueError) as exc:  # ValueError: a NUL byte in the path
        raise InputError(path, f"cannot read the file: {getattr(exc, 'strerror', None) or exc}"
                         ) from None
    if len(data) > limit:
        raise InputError(path, f"is larger than any {what} ({limit / 2 ** 20:.0f} MB at most)")
    return data


def read_source_text_bytes(path, what: str = "file", kind: str = "text") -> bytes:
    """`read_source_bytes` of a text file: one holding a NUL byte is an `InputError` naming
    its line (text never holds one; a sparse or binary file does)."""
    data = read_source_bytes(path, what, kind)
    nul = data.find(b"\x00")
    if nul >= 0:
        raise InputError(path, f"holds a NUL byte, so it is not a {what} (binary data, or a "
                               "file cut short)", line=data.count(b"\n", 0, nul) + 1)
    return data


def decode_text(data: bytes) -> str:
    """UTF-8 (with or without a BOM) where the bytes are valid UTF-8, else latin-1 (which
    accepts any bytes: HDM05 headers hold a latin-1 ``\\xfc``)."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")
