"""Solver noise: what numerical libraries print while schedgen works is counted, not shown.

CasADi and IPOPT warnings (``NaN detected for output f``: thousands of lines on a hostile
condition such as a 89.9 deg climb), numpy ``RuntimeWarning`` and a user model's prints to stderr
are captured around the per-point stages; the CLI prints one note with the count and the first
message. What each point's failure means is in its stored reason.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Iterator
from dataclasses import dataclass

__all__ = ["Captured", "capture_stderr", "note"]


@dataclass
class Captured:
    """Lines written to stderr inside :func:`capture_stderr`."""

    count: int = 0
    first: str = ""


@contextlib.contextmanager
def capture_stderr() -> Iterator[Captured]:
    """Redirect ``sys.stderr`` (where CasADi's warnings and Python warnings go) into a count."""
    out = Captured()
    buf = io.StringIO()
    try:
        with contextlib.redirect_stderr(buf):
            yield out
    finally:
        lines = [line for line in buf.getvalue().splitlines() if line.strip()]
        out.count = len(lines)
        out.first = " ".join(lines[0].split())[:200] if lines else ""


def note(count: int, first: str) -> str | None:
    """The one-line note for ``count`` suppressed lines (None if there were none)."""
    if not count:
        return None
    return f"note: {count:,} solver message line(s) were suppressed (first: {first}); see each point's reason"

