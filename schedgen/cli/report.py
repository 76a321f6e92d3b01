"""``schedgen report``: one self-contained HTML page about a schedule (:mod:`schedgen.export.report`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from schedgen.cli.exit_codes import Quiet, as_typed

from schedgen.errors import SchedgenError

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    """Add ``report`` to ``app``."""

    @app.command()
    def report(
        schedule_file: Annotated[Path, typer.Argument(help="Schedule file.")],
        output: Annotated[Path, typer.Option("--output", "-o", help="HTML file to write, e.g. report.html.")],
        loop: Annotated[Optional[list[str]], typer.Option("--loop", "-l", help="Loop name (repeatable; default: all).")] = None,
        at: Annotated[Optional[str], typer.Option(
            "--at", help="Also show the loops at this flight condition, e.g. --at altitude=10000,airspeed=500.")] = None,
        quiet: Quiet = False,
    ) -> None:
        """Write one self-contained HTML report: envelope, gains, margins, failures, provenance (needs: pip install schedgen[plot])."""
        from schedgen.cli.consumers import _fail, _once, _parse_at
        from schedgen.export.report import write_report

        try:
            point = _parse_at([p for p in at.split(",") if p.strip()], "report") if at else None
            path = write_report(schedule_file, as_typed(output), _once(loop), point)
        except SchedgenError as exc:
            _fail(exc, cli_hint=True)
        if not quiet:
            typer.echo(f"wrote {path}")
