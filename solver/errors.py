"""The one error type for bad input, raised at the edge and shown to the user as one line."""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """A file, configuration or argument the user gave is not acceptable.

    The message names the source (a file path, or a flag) and, where there is one, the place in
    it (``line 12`` or ``frame 40``), formatted like a compiler diagnostic::

        walk.bvh:line 12: expected 3 numbers after OFFSET, got 'a b'
    """

    def __init__(self, source: str | Path, message: str, *, line: int | None = None,
                 frame: int | None = None):
        self.source = str(source)
        self.line = line
        self.frame = frame
        self.reason = message
        where = ""
        if line is not None:
            where = f":line {line}"
        elif frame is not None:
            where = f":frame {frame}"
        super().__init__(f"{self.source}{where}: {message}")
