"""The one error type for bad input, raised at the edge and shown to the user as one line."""

from __future__ import annotations

import re
from pathlib import Path

#: The longest stretch of a message quoted from the user's input, characters: a longer one
#: (a 5000-character token, a 400-digit number, a binary run) is shown by its start and
#: length.
MAX_QUOTED_CHARS = 80
#: The longest message, characters, its source included (the reason is cut to fit, to no
#: fewer than `MIN_REASON_CHARS`).
MAX_MESSAGE_CHARS = 300
MIN_REASON_CHARS = 80
# quoted and unbroken stretches that hold no path (a path names the file: kept whole)
_LONG_RUN = re.compile(r"""'[^'/\\]{%d,}'|"[^"/\\]{%d,}"|[^\s'"/\\]{%d,}""" % (
    (MAX_QUOTED_CHARS + 1,) * 3))


def shortened(message: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """``message`` on one line, each quoted or unbroken stretch that holds no path over
    `MAX_QUOTED_CHARS` cut to its start and its length, and the whole cut to ``limit``
    characters."""
    def cut(match: re.Match) -> str:
        text = match.group(0)
        return f"{text[:MAX_QUOTED_CHARS - 20]}... ({len(text)} characters)"

    one_line = " ".join(str(message).split("\n"))
    short = _LONG_RUN.sub(cut, one_line)
    if len(short) > limit:
        short = short[:limit - 3] + "..."
    return short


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
        where = ""
        if line is not None:
            where = f":line {line}"
        elif frame is not None:
            where = f":frame {frame}"
        message = shortened(message, max(MAX_MESSAGE_CHARS - len(self.source) - len(where) - 2,
                                         MIN_REASON_CHARS))
        self.reason = message
        super().__init__(f"{self.source}{where}: {message}")
