"""Writing files so that no reader ever sees a half-written one."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: Permissions of a new file, as ``open`` would give it (mkstemp's are 0600).
_NEW_FILE_MODE = 0o666 & ~_umask()


def check_output_path(path: str | Path, option: str | None = None) -> Path:
    """``path`` as a Path, checked before any work is done for it: its folder exists and it
    is not itself a directory (`solver.errors.InputError` naming the path, and ``option``
    if given, otherwise)."""
    from solver.errors import InputError

    path = Path(path)
    where = path if option is None else f"{option} {path}"
    if not path.parent.is_dir():
        raise InputError(where, f"the folder {path.parent} does not exist")
    if path.is_dir():
        raise InputError(where, "is a directory")
    return path


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, then rename it over
    ``path`` (atomic on POSIX). The file gets the permissions an existing ``path`` had, else
    those of a newly created file. On any error the temporary file is removed and ``path`` is
    left as it was."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        mode = path.stat().st_mode & 0o7777 if path.exists() else _NEW_FILE_MODE
        os.chmod(tmp_path, mode)
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write bytes atomically, flushed to disk before the rename."""
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
    atomic_write(path, write)


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> None:
    atomic_write_bytes(path, text.encode(encoding))
