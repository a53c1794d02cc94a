"""Suggestions for a mistyped name: ``did you mean ...?`` from the names that exist.

Outside the layers (it imports nothing of agpt), so that any message site can use it.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

#: How alike a known name must be to be suggested (difflib's ratio, 0..1).
CUTOFF = 0.6


def close_names(name: str, known: Iterable[str], n: int = 3) -> list[str]:
    """Up to ``n`` known names nearest ``name``, nearest first (none when nothing is close)."""
    return difflib.get_close_matches(name, list(known), n=n, cutoff=CUTOFF)


def did_you_mean(name: str, known: Iterable[str], *, list_all_if_none: bool = True) -> str:
    """``did you mean 'a' or 'b'?`` when some known names are close to ``name``; otherwise
    ``known: a, b, c`` (or "" with ``list_all_if_none=False``)."""
    names = list(known)
    close = close_names(name, names)
    if close:
        return "did you mean " + " or ".join(repr(c) for c in close) + "?"
    return f"known: {', '.join(names)}" if list_all_if_none else ""
