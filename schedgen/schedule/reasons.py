"""Reasons counted by kind, with their numbers shown as ranges (never masked).

Reasons of the same kind differ only in their numbers (``throttle 1.159 above limits [0, 1]``);
they are grouped by :func:`schedgen.schedule.file.reason_pattern` and each group is shown with
every number that varies replaced by its range over the group (``throttle 1.02-1.61 above limits
[0, 1]``), so a summary line or a plot legend keeps the values an engineer needs.
"""

from __future__ import annotations

import collections
import re
from collections.abc import Iterable

from schedgen.schedule.file import reason_pattern

__all__ = ["summarize_reasons"]

_NUMBER = re.compile(r"-?\d+(\.\d+)?(e[-+]?\d+)?")


def _merge(texts: list[str]) -> str:
    """One text for reasons of one pattern: numbers that vary become ``min-max``."""
    first = texts[0]
    numbers = [[m.group(0) for m in _NUMBER.finditer(t)] for t in texts]
    if len(texts) == 1 or any(len(n) != len(numbers[0]) for n in numbers):
        return first
    parts, at = [], 0
    for k, m in enumerate(_NUMBER.finditer(first)):
        parts.append(first[at:m.start()])
        column = [n[k] for n in numbers]
        if len(set(column)) == 1:
            parts.append(column[0])
        else:
            values = [float(v) for v in column]
            lo, hi = min(values), max(values)
            parts.append(f"{lo:.4g} to {hi:.4g}" if lo < 0 or hi < 0 else f"{lo:.4g}-{hi:.4g}")
        at = m.end()
    parts.append(first[at:])
    return "".join(parts)


def summarize_reasons(texts: Iterable[str], split: bool = True) -> list[tuple[str, int]]:
    """Count reasons by kind, most common first, each with its numbers as ranges.

    Parameters
    ----------
    texts : iterable of str
        Stored reasons (``''`` entries are skipped).
    split : bool
        Count every ``"; "``-separated part of a reason on its own (a trim can fail for several
        reasons at once).

    Returns
    -------
    list of (str, int)
        ``(text, count)``: the text is a real reason when the group has one member, otherwise
        the group's reasons with their varying numbers shown as ``min-max``.
    """
    groups: dict[str, list[str]] = collections.defaultdict(list)
    for text in texts:
        if not text:
            continue
        for part in (text.split("; ") if split else [text]):
            groups[reason_pattern(part)].append(part.strip())
    ranked = sorted(groups.values(), key=lambda g: -len(g))
    return [(_merge(g), len(g)) for g in ranked]
