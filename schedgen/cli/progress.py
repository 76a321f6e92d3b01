"""Progress and summary tables for the CLI (rich, which typer brings).

:class:`StageProgress` is a ``progress(done, total)`` callback. On a terminal it draws a rich
progress bar on stderr with the count, the rate in points/s and the time remaining; when stderr is
not a terminal (a log file, CI) it writes plain lines instead, never a carriage return: one at the
start, one at most every :attr:`StageProgress.interval` seconds, one at the end.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

__all__ = ["StageProgress", "print_table"]


class StageProgress:
    """Progress of one stage over ``total`` grid points (rich bar on a terminal, plain lines otherwise).

    Parameters
    ----------
    label : str
        What is counted, e.g. ``"trim"`` or ``"run (trim, linearize, design, margins)"``.
    quiet : bool
        Draw nothing.
    stream : file, optional
        Default ``sys.stderr``.
    interval : float
        Seconds between plain lines.
    unit : str
        What ``done`` and ``total`` count (``"points"``, ``"samples"``).
    """

    def __init__(self, label: str, quiet: bool = False, stream: Any = None, interval: float = 5.0,
                 unit: str = "points") -> None:
        self.label, self.quiet, self.interval, self.unit = label, quiet, interval, unit
        self.stream = stream if stream is not None else sys.stderr
        self.t0: float | None = None
        self.last = 0.0
        self._bar: Any = None
        self._task: Any = None
        self.finished = False
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def _start(self, total: int) -> None:
        self.t0 = time.monotonic()
        if self.tty:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn(self.unit),
                TextColumn("{task.fields[rate]}"), TextColumn("elapsed"), TimeElapsedColumn(), TextColumn("ETA"),
                TimeRemainingColumn(), console=Console(file=self.stream), transient=False,
            )
            self._bar.start()
            self._task = self._bar.add_task(self.label, total=total, rate="")
        else:
            self._line(0, total)

    def _line(self, done: int, total: int) -> None:
        elapsed = time.monotonic() - (self.t0 or time.monotonic())
        text = f"{self.label}: {done}/{total} {self.unit}"
        if done and elapsed > 0:
            rate = done / elapsed
            eta = (total - done) / rate if rate > 0 else float("inf")
            text += f" ({100 * done / max(total, 1):.0f} %, {rate:.0f} {self.unit}/s, {elapsed:.1f} s elapsed, ETA {eta:.0f} s)"
        self.stream.write(text + "\n")
        self.stream.flush()
        self.last = time.monotonic()

    def __call__(self, done: int, total: int) -> None:
        if self.quiet or self.finished:
            return
        if self.t0 is None:
            self._start(total)
        if self.tty:
            elapsed = time.monotonic() - (self.t0 or 0.0)
            rate = f"{done / elapsed:.0f} {self.unit}/s" if done and elapsed > 0 else ""
            self._bar.update(self._task, completed=done, total=total, rate=rate)
        elif done >= total or time.monotonic() - self.last >= self.interval:
            self._line(done, total)
        if done >= total:
            self.close()

    def close(self) -> None:
        """Stop drawing (idempotent); the CLI calls it when the stage ends or is interrupted."""
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
        self.finished = True

    def __enter__(self) -> StageProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def print_table(title: str, header: Sequence[str], rows: Sequence[Sequence[Any]], numeric: Sequence[int] = (),
                caption: str | None = None) -> None:
    """A summary as a rich table on stdout (cells are plain text: no markup is interpreted).

    Parameters
    ----------
    title : str
    header : sequence of str
        Column titles.
    rows : sequence of sequence
        Cell values (shown with ``str``).
    numeric : sequence of int
        Right-aligned columns.
    caption : str, optional
        A line under the table.
    """
    if not sys.stdout.isatty():
        text = _plain_table(title, header, rows, numeric, caption)
        if text is not None:  # what rich prints for a log or pipe, without importing it (~20 ms)
            sys.stdout.write(text)
            return
    from rich import box
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    table = Table(title=Text(title), box=box.SIMPLE_HEAD, caption=Text(caption) if caption else None,
                  title_justify="left", caption_justify="left")
    for k, h in enumerate(header):
        table.add_column(Text(h), justify="right" if k in numeric else "left", overflow="fold")
    for row in rows:
        table.add_row(*(Text(str(v)) for v in row))
    probe = Console(file=sys.stdout)
    # a terminal wraps at its width; a log or pipe gets the table at its natural width (up to 200)
    Console(file=sys.stdout, width=probe.width if probe.is_terminal else 200, soft_wrap=False).print(table)


def _plain_table(title: str, header: Sequence[str], rows: Sequence[Sequence[Any]], numeric: Sequence[int],
                 caption: str | None) -> str | None:
    """:func:`print_table`'s table as rich renders it off a terminal (``box.SIMPLE_HEAD``, cell
    padding 1, natural width), or ``None`` where rich would wrap or fold (then rich renders it)."""
    cells = [[str(h) for h in header], *[[str(v) for v in row] for row in rows]]
    texts = [c for row in cells for c in row] + [title, caption or ""]
    if any(not t.isascii() or not t.isprintable() for t in texts):  # wide characters, newlines
        return None
    widths = [max(len(row[k]) for row in cells) for k in range(len(header))]
    width = sum(widths) + 3 * len(widths) + 1
    if width > 200 or len(title) > width or len(caption or "") > width:
        return None

    def line(row: Sequence[str]) -> str:
        return " " + " ".join(f" {c.rjust(w) if k in numeric else c.ljust(w)} " for k, (c, w) in enumerate(zip(row, widths))) + " "

    out = [title.ljust(width), " " * width, line(cells[0]), " " + "\u2500" * (width - 2) + " ", *map(line, cells[1:]),
           " " * width]
    if caption:
        out.append(caption.ljust(width))
    return "\n".join(out) + "\n"
