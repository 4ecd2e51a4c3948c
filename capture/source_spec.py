"""The options of a ``--source`` value: ``SCHEME:ARGUMENT?key=value&key=value``.

`split_options` is the one parser of the query part for every camera scheme (``stereo:``,
``depthai:``, ``raw:``); each scheme names the keys it takes.
"""

from __future__ import annotations

from solver.errors import InputError

__all__ = ["split_options"]


def split_options(spec: str, allowed: tuple[str, ...]) -> tuple[str, dict[str, str]]:
    """``spec`` without its query, and the query's options {key: value}. An `InputError`
    naming ``--source`` for a key not in ``allowed``, a repeated key or an empty value."""
    head, _, query = str(spec).partition("?")
    options: dict[str, str] = {}
    for item in filter(None, query.split("&")):
        key, eq, value = (part.strip() for part in item.partition("="))
        if not eq or key not in allowed or key in options or not value:
            known = ", ".join(f"{k}=..." for k in allowed) or "none"
            raise InputError("--source", f"{spec!r}: unknown, repeated or empty option "
                                         f"{item!r}; options: {known}")
        options[key] = value
    return head, options
