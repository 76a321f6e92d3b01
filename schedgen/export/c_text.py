"""Text written into the C header (:mod:`schedgen.export.c`, :mod:`schedgen.export.c_adaptive`).

Names, units and attributes come from the schedule file (a user model's, or a tampered file's):
inside a C comment a ``*/`` would end it and turn the rest of the text into code.
"""

from __future__ import annotations

__all__ = ["comment_text"]


def comment_text(text: object) -> str:
    """``text`` made safe inside a C block comment (no ``*/`` to end it, no ``/*`` for -Wcomment)."""
    return str(text).replace("*/", "* /").replace("/*", "/ *")
