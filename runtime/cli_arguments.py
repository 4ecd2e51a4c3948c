"""The command line's argument types and its parser: each value checked as it is parsed, and
every error one line on stderr with exit status 2 (`runtime.cli`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from solver.errors import MAX_MESSAGE_CHARS, MIN_REASON_CHARS, shortened

__all__ = ["EXIT_BAD_INPUT", "int_from", "count", "positive_count", "output_file", "orders",
           "OneLineParser"]

EXIT_BAD_INPUT = 2


def int_from(low: int):
    """An argparse type: a whole number of at least ``low``."""
    def parse(text: str) -> int:
        value = int(text)
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value
    parse.__name__ = "whole number"
    return parse


def output_file(text: str) -> Path:
    """An argparse type: a file to write, whose folder exists and which is not a folder
    (`solver.files.check_output_path`), checked before any work is done."""
    path = Path(text)
    if not path.parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: the folder {path.parent} does not exist")
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; give a file to write")
    return path


count = int_from(0)
positive_count = int_from(1)


def orders(text: str) -> list[int]:
    """``1-5`` or ``1,3,5``."""
    if "-" in text:
        lo, hi = (int(v) for v in text.split("-", 1))
        values = list(range(lo, hi + 1))
    else:
        values = [int(v) for v in text.split(",")]
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"orders must be >= 1, got {text!r}")
    return values


class OneLineParser(argparse.ArgumentParser):
    """argparse's parser whose errors are one line on stderr, exit status 2, as every other
    bad input's (the usage is one ``--help`` away)."""

    def error(self, message: str):
        head, tail = f"{self.prog}: error: ", " (see --help)"
        limit = max(MAX_MESSAGE_CHARS - len(head) - len(tail), MIN_REASON_CHARS)
        self.exit(EXIT_BAD_INPUT, f"{head}{shortened(message, limit)}{tail}\n")
