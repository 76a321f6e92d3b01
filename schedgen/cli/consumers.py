"""CLI commands that consume a finished schedule: ``lookup``, ``check``, ``plot``, ``export-c``.

Thin wrappers over :mod:`schedgen.schedule.lookup`, :mod:`schedgen.analysis.check`, :mod:`schedgen.export.plot` and
:mod:`schedgen.export.c`; :func:`register` adds them to the ``schedgen`` typer app. Every
:class:`~schedgen.errors.SchedgenError` becomes one line ``error: ...`` on stderr and exit code 1.
"""

from __future__ import annotations

import enum
import json
import warnings
from pathlib import Path
from typing import Annotated, Any, Optional

import numpy as np
import typer

from schedgen.cli.exit_codes import (
    REQUIREMENTS_NOT_MET,
    USAGE_ERROR,
    USER_ERROR,
    OptionValueError,
    Quiet,
    as_typed,
    option_number,
)
from schedgen.cli.exit_codes import fail as _exit_fail
from schedgen.errors import SchedgenError

__all__ = ["register", "CHECK_FAILED_EXIT"]

#: Exit code of ``schedgen check`` when it ran and found failing cells (1 is an error, 2 a usage error).
CHECK_FAILED_EXIT = REQUIREMENTS_NOT_MET


def _fail(exc: SchedgenError, cli_hint: bool = False) -> None:
    text = str(exc)
    if cli_hint:  # the Python keyword in the message becomes the CLI option
        text = text.replace("use holes='nearest'", "use --holes nearest")
    _exit_fail(text, USAGE_ERROR if isinstance(exc, OptionValueError) else USER_ERROR)


class HoleMode(str, enum.Enum):
    """``--holes``: what a query touching a node without a design does."""

    error = "error"
    nearest = "nearest"


class Method(str, enum.Enum):
    """``--method``: the interpolation scheme."""

    linear = "linear"
    nearest = "nearest"
    cubic = "cubic"


class Extrapolate(str, enum.Enum):
    """``--extrapolate``: outside the grid."""

    clamp = "clamp"
    error = "error"


def _parse_at(items: list[str], command: str = "lookup") -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise OptionValueError(f"{command}: --at {item!r}: expected NAME=VALUE with a finite number, e.g. --at xcg=0.3")
        if name.strip() in out:
            raise SchedgenError(f"lookup: --at {name.strip()} given twice ({out[name.strip()]:g} and {value}); give each axis once")
        out[name.strip()] = option_number(value, f"{command}: --at {name.strip()}")
    return out


def _matrix_text(name: str, value: np.ndarray, rows: list[str], cols: list[str], unit: str) -> list[str]:
    lines = [f"{name}  [{unit}]"]
    if value.size == 0:
        return lines + ["  (empty)"]
    fmt = lambda v: f"{v: .6g}"  # noqa: E731
    if not cols:  # vector: one row per label
        w = max(len(r) for r in rows)
        return lines + [f"  {r:<{w}}  {fmt(v)}" for r, v in zip(rows, value)]
    w = max(len(r) for r in rows)
    cw = max(12, *(len(c) for c in cols))
    lines.append("  " + " " * w + "  " + "  ".join(f"{c:>{cw}}" for c in cols))
    for r, row in zip(rows, value):
        lines.append(f"  {r:<{w}}  " + "  ".join(f"{fmt(v):>{cw}}" for v in row))
    return lines


def _gains_json(g: Any) -> dict[str, Any]:
    from schedgen.schedule.lookup import FIELDS

    out: dict[str, Any] = {
        "loop": g.loop, "point": {k: float(v) for k, v in g.point.items()}, "method": g.method,
        "outside_grid_clamped": bool(g.outside), "filled": bool(g.filled),
        "filled_nodes": [{"node": n.node, "source": n.source, "reason": n.reason} for n in g.filled_nodes],
        "control_law": g.control_law,
        "labels": {"states": list(g.states), "inputs": list(g.inputs), "outputs": list(g.outputs),
                   "ref_states": list(g.ref_states), "commands": list(g.commands)},
        "units": dict(g.units),
    }
    for name in FIELDS:
        rows, cols = g.labels(name)
        out[name] = {"rows": rows, "columns": cols, "unit": g.field_unit(name), "values": g.get(name).tolist()}
    return out


def _adaptive_lookup(sched: Any, name: str, point: dict[str, float], **options: str) -> Any:
    """The loop's adaptive data at the point, the reason it has none there (str), or None (no adaptive design)."""
    from schedgen.errors import LookupError_

    if name not in sched.adaptive_loops:
        return None
    try:
        return sched.lookup_adaptive(name, **options, **point)
    except LookupError_ as exc:  # e.g. an adaptive hole where the baseline is designed: the gains still stand
        return str(exc)


def _json_value(v: Any) -> Any:
    """A stored attribute as strict JSON (arrays as lists, NaN as null: e.g. an unset deadzone_e0)."""
    v = v.tolist() if isinstance(v, (np.ndarray, np.generic)) else v
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return [_json_value(x) for x in v] if isinstance(v, list) else v


def _adaptive_json(a: Any) -> dict[str, Any]:
    from schedgen.schedule.adaptive_lookup import ADAPTIVE_FIELDS

    if isinstance(a, str):
        return {"error": a}
    out: dict[str, Any] = {"mode": a.mode, "filled": bool(np.any(a.filled)),
                           "spec": {k: _json_value(v) for k, v in a.spec.items() if k != "long_name"},
                           "gamma": {"rows": list(a.regressor), "values": np.asarray(a.gamma).tolist()}}
    for name in ADAPTIVE_FIELDS:
        rows, cols = a.labels(name)
        out[name] = {"rows": rows, "columns": cols, "unit": a.field_unit(name), "values": np.asarray(getattr(a, name)).tolist()}
    return out


def _adaptive_text(a: Any) -> list[str]:
    from schedgen.schedule.adaptive_lookup import ADAPTIVE_FIELDS

    if isinstance(a, str):
        return [f"adaptive: not available here: {a}"]
    lines = [f"adaptive ({a.mode}; Theta and x_m are states of the law, not tables)"]
    for name in ADAPTIVE_FIELDS:
        rows, cols = a.labels(name)
        value = np.asarray(getattr(a, name))
        if not rows:  # a scalar per node (e0)
            lines.append(f"{name}  [{a.field_unit(name)}]  {float(value): .6g}")
            continue
        lines += _matrix_text(name, value, rows, cols, a.field_unit(name))
    lines += _matrix_text("gamma", np.asarray(a.gamma), list(a.regressor), [], "(input unit / regressor unit)^2")
    return lines


def _once(loops: Optional[list[str]]) -> Optional[list[str]]:
    """``--loop`` values without repeats, in order (``-l pitch -l pitch`` exported two definitions
    of every pitch table and function into one C header); None for all loops."""
    return list(dict.fromkeys(loops)) if loops else None


def register(app: typer.Typer) -> None:
    """Add ``lookup``, ``check``, ``plot`` and ``export-c`` to ``app``."""

    @app.command()
    def lookup(
        schedule_file: Annotated[Path, typer.Argument(help="Schedule file with designs (schedgen design).")],
        loop: Annotated[Optional[list[str]], typer.Option("--loop", "-l", help="Loop name (repeatable; default: all loops).")] = None,
        altitude: Annotated[Optional[float], typer.Option(help="Altitude, in the file's unit.")] = None,
        airspeed: Annotated[Optional[float], typer.Option(help="Airspeed, in the file's unit.")] = None,
        at: Annotated[Optional[list[str]], typer.Option("--at", help="NAME=VALUE for any grid axis (repeatable, or NAME=VALUE,NAME=VALUE), e.g. --at xcg=0.3.")] = None,
        method: Annotated[Method, typer.Option(help="Interpolation scheme.")] = Method.linear,
        holes: Annotated[HoleMode, typer.Option(help="At a node without a design: error, or fill from the nearest designed node.")] = HoleMode.error,
        extrapolate: Annotated[Extrapolate, typer.Option(help="Outside the grid: clamp onto it, or error.")] = Extrapolate.clamp,
        as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of labelled tables.")] = False,
    ) -> None:
        """Print the interpolated gains (labelled, with units) of a loop at one flight condition, and
        for a loop with [design.adaptive] its interpolated adaptive data (Schedule.lookup_adaptive)."""
        from schedgen.schedule.lookup import FIELDS, HoleFilledWarning, open_schedule

        try:
            # option values first (a usage error before the file is read); 'a=1,b=2' as plot and report take it
            point = _parse_at([p for item in at or [] for p in item.split(",") if p.strip()])
            for name, value in (("altitude", altitude), ("airspeed", airspeed)):
                if value is not None:
                    value = option_number(str(value), f"lookup: --{name}")  # nan, inf: a usage error like 0x10
                    if name in point and point[name] != value:
                        raise SchedgenError(f"lookup: {name} given twice (--{name} {value:g} and --at {name}={point[name]:g})")
                    point[name] = value
            sched = open_schedule(schedule_file)
            missing = [a for a in sched.axes if a not in point]
            if missing:
                raise SchedgenError(f"lookup: give a value for every grid axis {list(sched.axes)}; missing {missing} "
                                    "(--altitude, --airspeed, or --at NAME=VALUE)")
            names = list(dict.fromkeys(loop)) if loop else list(sched.loops)  # a loop given twice: once
            with warnings.catch_warnings(record=True) as caught:  # shown as notes below, not as raw Python warnings
                warnings.simplefilter("always")
                options = dict(method=method.value, holes=holes.value, extrapolate=extrapolate.value)
                results = [sched.lookup(n, **options, **point) for n in names]
                adaptive = [_adaptive_lookup(sched, n, point, **options) for n in names]
        except SchedgenError as exc:
            _fail(exc, cli_hint=True)
        for w in caught:
            if not issubclass(w.category, HoleFilledWarning):
                typer.echo(f"warning: {w.message}", err=True)
        if as_json:
            doc = {"file": str(schedule_file), "axes": list(sched.axes), "axis_units": sched.axis_units,
                   "loops": [{**_gains_json(g), **({"adaptive": _adaptive_json(a)} if a is not None else {})}
                             for g, a in zip(results, adaptive)]}
            typer.echo(json.dumps(doc, indent=2))
            return
        where = ", ".join(f"{a} = {point[a]:g} {sched.axis_units.get(a, '')}".rstrip() for a in sched.axes)
        for g, a in zip(results, adaptive):
            typer.echo(f"loop '{g.loop}' at {where} ({g.method})")
            if g.outside:
                typer.echo("  note: outside the grid; clamped onto it")
            for n in g.filled_nodes:
                typer.echo(f"  note: used filled hole {n}")
            for name in FIELDS:
                rows, cols = g.labels(name)
                for line in _matrix_text(name, g.get(name), rows, cols, g.field_unit(name)):
                    typer.echo("  " + line)
            typer.echo(f"  control law: {g.control_law}")
            if a is not None:
                for line in _adaptive_text(a):
                    typer.echo("  " + line)
            typer.echo("")

    @app.command()
    def check(
        schedule_file: Annotated[Path, typer.Argument(help="Schedule file with designs (schedgen design).")],
        config: Annotated[Optional[Path], typer.Option("--config", "-c", help="Config whose [margins] replaces the stored one.")] = None,
        loop: Annotated[Optional[list[str]], typer.Option("--loop", "-l", help="Loop name (repeatable; default: all).")] = None,
        limit: Annotated[int, typer.Option(min=0, help="Cells listed per loop at most.")] = 30,
        quiet: Quiet = False,
    ) -> None:
        """Check the schedule between grid points: re-trim at cell centres, apply the interpolated gains, report stability and input margins.

        Exit code 0 when every checked cell passes, 3 when some cell fails or a loop has no cell
        that could be checked (every cell has a corner without a design or an untrimmable centre:
        nothing was shown), 1 on an error.
        """
        from schedgen.analysis.check import check_schedule, format_report
        from schedgen.noise import capture_stderr, note

        try:
            with capture_stderr() as noise:  # solver warnings of the re-trims: counted, not shown
                result = check_schedule(schedule_file, config, _once(loop))
        except SchedgenError as exc:
            _fail(exc)
        if not quiet:
            for line in format_report(result, limit=limit):
                typer.echo(line)
            if note(noise.count, noise.first):
                typer.echo(note(noise.count, noise.first), err=True)
        if result.unchecked:  # a vacuous pass is no pass: say why, also with -q (as --strict's line)
            typer.echo(result.unchecked_message(), err=True)
        if not result.passed:  # with -q the exit code alone says whether every cell passed
            raise typer.Exit(CHECK_FAILED_EXIT)

    @app.command()
    def plot(
        schedule_file: Annotated[Path, typer.Argument(help="Schedule file.")],
        output: Annotated[Path, typer.Option("--output", "-o", help="Directory for the PNG files.")],
        loop: Annotated[Optional[list[str]], typer.Option("--loop", "-l", help="Loop name (repeatable; default: all).")] = None,
        at: Annotated[Optional[list[str]], typer.Option(
            "--at", help="Also plot Bode, Nichols and step responses at this flight condition: "
                         "NAME=VALUE,NAME=VALUE for every grid axis, e.g. --at altitude=10000,airspeed=500.")] = None,
        holes: Annotated[Optional[HoleMode], typer.Option(
            help="At a hole with --at: error (default), or fill from the nearest designed node.")] = None,
        quiet: Quiet = False,
    ) -> None:
        """Plot the envelope map, gains and margins against airspeed, and with --at the loops at one
        flight condition (needs: pip install schedgen[plot])."""
        from schedgen.export.plot import plot_schedule
        from schedgen.export.point import plot_point
        from schedgen.noise import capture_stderr

        try:
            if holes is not None and not at:  # it would be silently ignored
                raise OptionValueError(f"plot: --holes {holes.value} applies to the --at point plots only; "
                                       "give --at NAME=VALUE,... or drop --holes")
            holes = holes or HoleMode.error
            written = []
            with capture_stderr():  # matplotlib's font-cache and backend chatter is not an error
                if at:  # first: a bad point fails before anything is drawn
                    point = _parse_at([part for item in at for part in item.split(",") if part.strip()], "plot")
                    try:
                        written += plot_point(schedule_file, output, point, _once(loop), holes=holes.value)
                    except SchedgenError as exc:  # the lookup's message, about this command's --at
                        text = str(exc)
                        if not text.startswith("lookup: "):
                            raise
                        raise SchedgenError("plot --at: " + text[len("lookup: "):]) from None
                written = plot_schedule(schedule_file, output, _once(loop)) + written
        except SchedgenError as exc:
            _fail(exc, cli_hint=True)
        for p in [] if quiet else written:
            typer.echo(f"wrote {p}")

    @app.command("export-c")
    def export_c_cmd(
        schedule_file: Annotated[Path, typer.Argument(help="Schedule file with designs (schedgen design).")],
        output: Annotated[Path, typer.Option("--output", "-o", help="C header to write, e.g. gains.h.")],
        loop: Annotated[Optional[list[str]], typer.Option("--loop", "-l", help="Loop name (repeatable; default: all).")] = None,
        prefix: Annotated[str, typer.Option(help="Prefix of every C identifier.")] = "schedgen",
        quiet: Quiet = False,
    ) -> None:
        """Write a self-contained C99 header: tables and a static inline multilinear lookup per loop."""
        from schedgen.export.c import check_prefix, export_c

        try:
            check_prefix(prefix)
        except SchedgenError as exc:  # a bad option value: a usage error, before the file is opened
            _exit_fail(str(exc), USAGE_ERROR)
        try:
            path = export_c(schedule_file, as_typed(output), _once(loop), prefix)
        except SchedgenError as exc:
            _fail(exc)
        if not quiet:
            typer.echo(f"wrote {path}")
