"""``schedgen export-jsbsim``: the schedule as a JSBSim flight control system (:mod:`schedgen.export.jsbsim`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from schedgen.cli.exit_codes import Quiet, as_typed, fail
from schedgen.errors import SchedgenError

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    """Add ``export-jsbsim`` to the ``schedgen`` app."""

    @app.command("export-jsbsim")
    def export_jsbsim_cmd(
        schedule_file: Annotated[Path, typer.Argument(help="Schedule of a JSBSim aircraft (model jsbsim:...).")],
        output: Annotated[Path, typer.Option("--output", "-o", help="JSBSim system XML to write, e.g. fcs.xml.")],
        loop: Annotated[Optional[list[str]], typer.Option("--loop", "-l", help="Loop name (repeatable; default: all).")] = None,
        quiet: Quiet = False,
    ) -> None:
        """Write the scheduled law as a JSBSim <system>: gain, trim and reference-model tables of altitude and
        airspeed, integrators and reference-model filters, surfaces written to the aircraft's properties."""
        from schedgen.export.jsbsim import write_fcs
        from schedgen.schedule import open_schedule

        try:
            loops = list(dict.fromkeys(loop or open_schedule(schedule_file).loops))  # a loop given twice: once
            path = write_fcs(schedule_file, loops, as_typed(output))
        except SchedgenError as exc:
            fail(exc)
        if not quiet:
            typer.echo(f"wrote {path}")
