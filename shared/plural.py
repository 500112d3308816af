"""Counts in words: ``plural(1, "row")`` is ``1 row``, ``plural(3, "row")`` ``3 rows``.

The one place the command line's and the services' messages get singular and plural right
(``wrote 1 row``, ``1 segment``); an irregular plural is given (``plural(n, "axis", "axes")``).
"""
from __future__ import annotations


def plural(n: int, word: str, many: str | None = None) -> str:
    """``n`` and ``word`` (singular for exactly 1, else ``many``, default ``word + "s"``)."""
    return f"{n} {word if n == 1 else (many or word + 's')}"
