"""The ``schedgen`` command line: thin typer commands over :mod:`schedgen.run.pipeline`.

Every :class:`~schedgen.errors.SchedgenError` becomes one line on stderr and exit code 1.
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from pathlib import Path
from typing import Annotated, Any, Optional

import numpy as np
import typer

from schedgen import __version__
from schedgen.cli.exit_codes import (
    REQUIREMENTS_NOT_MET,
    OptionValueError,
    Quiet,
    SchedgenGroup,
    as_typed,
    interrupted_code,
)
from schedgen.cli.exit_codes import fail as _exit_fail
from schedgen.cli.progress import StageProgress, print_table
from schedgen.errors import SchedgenError
from schedgen.noise import capture_stderr
from schedgen.noise import note as noise_note

__all__ = ["app"]

class _App(typer.Typer):
    """The ``schedgen`` typer app: a command line that names a command builds only that command.

    Typer turns every registered command into a click command (inspecting its signature and
    type hints) on each call, ~20 ms for the twelve commands; only the one invoked is needed.
    Anything else (``--help``, ``--version``, an unknown or misspelt command) builds them all,
    so help, suggestions and errors are unchanged.
    """

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        argv = kwargs.get("args", args[0] if args else None)
        argv = sys.argv[1:] if argv is None else list(argv)
        wanted = [c for c in self.registered_commands if argv and _command_name(c) == argv[0]]
        if len(wanted) != 1:
            return super().__call__(*args, **kwargs)
        every = self.registered_commands
        self.registered_commands = wanted
        try:
            return super().__call__(*args, **kwargs)
        finally:
            self.registered_commands = every


def _command_name(info: Any) -> str | None:
    """The name typer gives a registered command (its own, or the function's with dashes)."""
    from typer.main import get_command_name

    if info.name:
        return str(info.name)
    return get_command_name(info.callback.__name__) if info.callback is not None else None


app = _App(
    name="schedgen",
    help="Gain-scheduled model-following LQR PI design over a flight envelope.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=SchedgenGroup,
    rich_markup_mode=None,  # help texts render as written: "[[design]]" is config syntax, not markup
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"schedgen {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        Optional[bool], typer.Option("--version", callback=_version, is_eager=True, help="Show the version and exit.")
    ] = None,
) -> None:
    """Trim, linearize, design, analyse and look up gain schedules."""
    warnings.showwarning = _one_line_warning


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:  # type: ignore[no-untyped-def]
    """Python warnings on the CLI: one line ``warning: ...`` on stderr, no source line."""
    typer.echo(f"warning: {message}", err=True)


def _Progress(label: str, quiet: bool) -> StageProgress:
    """Progress of a stage on stderr (rich bar on a terminal, plain lines in logs)."""
    return StageProgress(label, quiet)


def _fail(exc: SchedgenError) -> None:
    _exit_fail(exc)


def _reason_classes(reasons: list[str]) -> list[tuple[str, int]]:
    """Count reasons by kind, most common first, with their numbers as ranges (never masked)."""
    from schedgen.schedule.reasons import (
        summarize_reasons,  # imports h5py: not for --help
    )

    return summarize_reasons(reasons)


def _trim_summary(env, seconds: float) -> None:  # type: ignore[no-untyped-def]
    total = env.feasible.size
    ok = int(env.feasible.sum())
    typer.echo(f"trim: {ok}/{total} points feasible in {seconds:.2f} s ({total / max(seconds, 1e-9):.0f} points/s)")
    reasons = [r for r, f in zip(env.reason.ravel(), env.feasible.ravel()) if not f]
    kinds = _reason_classes(reasons)
    if kinds:
        more = f"{len(kinds) - 8} more kinds in /trim/reason" if len(kinds) > 8 else None
        print_table("why points are infeasible (numbers: range over the points)", ["points", "reason"],
                    [[count, text] for text, count in kinds[:8]], numeric=(0,), caption=more)


MaxPoints = Annotated[
    Optional[int], typer.Option("--max-points", min=1, help="Accept grids up to this many points (default 1,000,000; "
                                "larger grids are refused with a time and size estimate).")
]
Strict = Annotated[bool, typer.Option("--strict", help="Exit with code 3 when a designed point misses the margin requirement.")]


def _inputs(config: Path, cfg) -> list[Path]:  # type: ignore[no-untyped-def]
    """Files a run reads: the config and a user model file (an output must be neither)."""
    from schedgen.models import model_files

    return [config, *model_files(cfg.model_name, cfg.base_dir)]  # a .py factory, a JSBSim aircraft .xml ...


def _notes(notes: list[str]) -> None:
    for line in notes:
        typer.echo(line, err=True)


def _requirement_failures(designs, results) -> int:  # type: ignore[no-untyped-def]
    """Designed points (summed over loops) that miss the margin requirement."""
    return sum(int(((np.asarray(d.result.designed) != 0) & (np.asarray(r.meets_requirements) == 0)).sum())
               for d, r in zip(designs, results))


def _strict_exit(designs, results) -> None:  # type: ignore[no-untyped-def]
    n = _requirement_failures(designs, results)
    if n:
        typer.echo(f"strict: {n} designed point(s) miss the margin requirement (exit code 3)", err=True)
        raise typer.Exit(REQUIREMENTS_NOT_MET)


@app.command()
def trim(
    config: Annotated[Path, typer.Argument(help="Configuration file (TOML).")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Schedule file to write (HDF5).")],
    workers: Workers = None,
    quiet: Quiet = False,
    max_points: MaxPoints = None,
) -> None:
    """Trim and linearize the model over the envelope grid and write FILE.h5."""
    from schedgen.run import pipeline
    from schedgen.safe_io import check_output, file_name

    notes: list[str] = []
    try:
        file_name(as_typed(output))
        cfg = pipeline.load_config(config)
        check_output(output, _inputs(config, cfg))
        t0 = time.perf_counter()
        with _Progress("trim (and linearize)", quiet) as bar:
            env = pipeline.trim_envelope(cfg, progress=bar, workers=workers or pipeline.default_workers(),
                                         max_points=max_points, notes=notes)
        pipeline.write_trim(env, output, _inputs(config, cfg))
    except SchedgenError as exc:
        _fail(exc)
    except KeyboardInterrupt as exc:
        typer.echo("\ninterrupted: nothing was written", err=True)
        raise typer.Exit(interrupted_code(exc)) from None
    if quiet:
        return
    _notes(notes)
    _trim_summary(env, time.perf_counter() - t0)
    typer.echo(f"wrote {output}")


ConfigOption = Annotated[
    Optional[Path], typer.Option("--config", "-c", help="Config whose [[design]]/[margins] replace the one stored in the file.")
]


def _analysis(path: Path, config: Optional[Path], command: str):  # type: ignore[no-untyped-def]
    from schedgen.config import check_same_envelope, read_text
    from schedgen.run import pipeline

    env = pipeline.read_envelope(path)
    text = read_text(config) if config is not None else env.config_text
    if config is not None:  # another [grid] or [model] would silently not be used
        check_same_envelope(text, env.config_text, f"{command}: --config '{config}'")
    if not text.strip():
        raise SchedgenError(f"'{path}' has no stored configuration (root attribute 'config'); give one with "
                            "--config CONFIG (the file is unchanged)")
    try:
        loops, margins = pipeline.parse_analysis(text, env)
    except SchedgenError as exc:
        if config is not None:
            raise
        # the user's config files are not at fault: say which text it is
        raise SchedgenError(f"{command}: the configuration stored in '{path}' (root attribute 'config') cannot be "
                            f"used: {exc}; give one with --config CONFIG") from None
    return env, loops, margins, text


def _tune_summary(d) -> None:  # type: ignore[no-untyped-def]
    """How many designed points meet all [design.tune] goals, and why the others do not."""
    t, r = d.tune, d.result
    designed = r.designed == 1
    typer.echo(f"tune '{r.name}': {int(t.tuned[designed].sum())}/{int(designed.sum())} designed points meet all goals ({t.goals})")
    reasons = [x for x, ok, tu in zip(t.tune_reason, designed, t.tuned) if ok and not tu]
    for text, count in _reason_classes(reasons)[:6]:
        typer.echo(f"  {count:6d} x {text}")


def _design_summary(designs, seconds: float) -> None:  # type: ignore[no-untyped-def]
    for d in designs:
        r = d.result
        typer.echo(f"design '{r.name}': {int(r.designed.sum())}/{r.n_points} points designed"
                   f" (max Riccati residual {float(np.nanmax(r.riccati_residual, initial=0.0)):.1e})")
        reasons = [x for x, ok in zip(r.reason, r.designed) if not ok and not x.startswith("trim infeasible")]
        for text, count in _reason_classes(reasons)[:5]:
            typer.echo(f"  {count:6d} x {text}")
        if getattr(d, "tune", None) is not None:
            _tune_summary(d)
    n = sum(int(d.result.designed.sum()) for d in designs)
    typer.echo(f"design: {len(designs)} loop(s) in {seconds:.2f} s ({n / max(seconds, 1e-9):.0f} loop-points/s)")


@app.command()
def design(
    schedule_file: Annotated[Path, typer.Argument(help="Schedule file written by 'schedgen trim'.")],
    config: ConfigOption = None,
    quiet: Quiet = False,
) -> None:
    """Design the LQR PI loops at every feasible point and add them to FILE.h5 (replacing any)."""
    from schedgen.run import pipeline
    from schedgen.safe_io import check_output

    try:
        env, loops, _, text = _analysis(schedule_file, config, "design")
        if not loops:
            raise SchedgenError("design: the config has no [[design]] tables; nothing to design (the file is unchanged)")
        pipeline.check_design_names(schedule_file, loops)  # a case clash found before the work, not after it
        check_output(schedule_file)  # replaced in place: not read-only, its directory writable (before the work)
        t0 = time.perf_counter()
        with capture_stderr() as noise:  # solver/numpy warnings: counted, not shown
            designs = pipeline.design_envelope(env, loops)
        notes = pipeline.write_design(schedule_file, env, designs, text) + [m for m in [noise_note(noise.count, noise.first)] if m]
    except SchedgenError as exc:
        _fail(exc)
    if not quiet:
        _design_summary(designs, time.perf_counter() - t0)
        typer.echo(f"wrote {schedule_file}")
        _notes(notes)


def _margins_summary(env, designs, results, spec, seconds: float, limit: int = 20) -> None:  # type: ignore[no-untyped-def]
    from schedgen.analysis.margins.results import MarginFailure

    req = spec.requirements
    typer.echo(f"margins: requirement +-{req.gain_margin_db:g} dB, |PM| >= {req.phase_margin_deg:g} deg")
    any_failed = False
    for d, res in zip(designs, results):
        designed = int(d.result.designed.sum())
        ok = int(res.meets_requirements.sum())
        typer.echo(f"margins '{d.result.name}': {ok}/{designed} designed points meet the requirement")
        if not res.failures:
            continue
        any_failed = True
        rows = []
        for failure in res.failures[:limit]:
            idx = np.unravel_index(failure.point, env.shape)
            rows.append([*(f"{values[i]:g}" for (_, values, _), i in zip(env.axes, idx)), failure.describe(convention=False)])
        more = f"... and {len(res.failures) - limit} more (all in /margins/{d.result.name}/failures)" \
            if len(res.failures) > limit else None
        print_table(f"loop '{d.result.name}': failed requirements", [*env.axis_names, "failure"], rows,
                    numeric=tuple(range(len(env.axes))), caption=more)
    if any_failed:
        typer.echo(f"(sign conventions: {MarginFailure.CONVENTIONS})")
    n = sum(int(d.result.designed.sum()) for d in designs)
    typer.echo(f"margins: {len(designs)} loop(s) in {seconds:.2f} s ({n / max(seconds, 1e-9):.0f} loop-points/s)")


@app.command()
def margins(
    schedule_file: Annotated[Path, typer.Argument(help="Schedule file with a design ('schedgen design').")],
    config: ConfigOption = None,
    strict: Strict = False,
    quiet: Quiet = False,
) -> None:
    """Compute stability margins of the config's loops and add them to FILE.h5 (replacing those loops' margins)."""
    from schedgen.run import pipeline
    from schedgen.safe_io import check_output

    try:
        env, loops, spec, text = _analysis(schedule_file, config, "margins")
        if not loops:
            raise SchedgenError("margins: the config has no [[design]] tables, so no loop to analyse "
                                "(the file is unchanged)")
        designs = pipeline.read_designs(schedule_file, env, loops)
        check_output(schedule_file)  # replaced in place: not read-only, its directory writable (before the work)
        t0 = time.perf_counter()
        with capture_stderr() as noise:
            results = pipeline.margins_envelope(designs, spec)
        notes = pipeline.write_margins(schedule_file, env, designs, results, spec, text) + [m for m in [noise_note(noise.count, noise.first)] if m]
    except SchedgenError as exc:
        _fail(exc)
    if not quiet:
        _margins_summary(env, designs, results, spec, time.perf_counter() - t0)
        typer.echo(f"wrote {schedule_file}")
        _notes(notes)
    if strict:
        _strict_exit(designs, results)


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


#: More worker processes than this only thrash (each holds a model and its solvers): a usage error.
MAX_WORKERS = max(8, 4 * _cores())

Workers = Annotated[
    Optional[int], typer.Option("--workers", "-j", min=1, max=MAX_WORKERS,
                                help="Worker processes (default: all cores). Results do not depend on it.")
]


@app.command()
def run(
    config: Annotated[Path, typer.Argument(help="Configuration file (TOML).")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Schedule file to write (HDF5).")],
    workers: Workers = None,
    resume: Annotated[bool, typer.Option("--resume", help="Finish an interrupted run of the same config, keeping its finished chunks.")] = False,
    dask: Annotated[bool, typer.Option("--dask", help="Distribute chunks on a local Dask cluster (pip install 'schedgen[dask]').")] = False,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="Distribute chunks on the Dask scheduler at this address.")] = None,
    chunk_points: Annotated[int, typer.Option("--chunk-points", min=1, help="Grid points per chunk (the unit of parallel and resumable work).")] = 512,
    no_simulate: Annotated[bool, typer.Option("--no-simulate", help="Skip the [[simulate]] scenarios (run 'schedgen simulate' later).")] = False,
    quiet: Quiet = False,
    max_points: MaxPoints = None,
    strict: Strict = False,
) -> None:
    """The whole pipeline: trim -> linearize -> design -> margins (-> simulate when [[simulate]] is given), into one FILE.h5."""
    from schedgen.cli.simulate import SampleProgress
    from schedgen.run import pipeline
    from schedgen.run.parallel import broken_pool
    from schedgen.safe_io import check_output, file_name

    n_workers = workers or pipeline.default_workers()
    partial = pipeline.partial_directory(output)
    try:
        if dask and scheduler:
            raise OptionValueError(f"--dask and --scheduler {scheduler!r} contradict each other: --dask starts a local "
                                   "cluster, --scheduler uses an existing one; give one of them")
        if scheduler and workers is not None:
            raise OptionValueError(f"--workers / -j {workers} with --scheduler {scheduler!r}: the existing cluster has its "
                                   "own workers; -j sets local worker processes (and the --dask cluster's size)")
        file_name(as_typed(output))
        cfg = pipeline.load_config(config)
        check_output(output, _inputs(config, cfg))
        t0 = time.perf_counter()
        stages = "trim, linearize, design, margins" if cfg.design else "trim, linearize"
        with _Progress(f"run ({stages})", quiet) as bar:
            result = pipeline.run(cfg, output, progress=bar, workers=n_workers, resume=resume,
                                  dask=dask, scheduler=scheduler, chunk_points=chunk_points, max_points=max_points,
                                  simulate=not no_simulate, simulate_progress=SampleProgress(quiet))
    except SchedgenError as exc:
        _fail(exc)
    except KeyboardInterrupt as exc:
        typer.echo(f"\ninterrupted: finished chunks are kept in {partial}; run again with --resume to finish", err=True)
        raise typer.Exit(interrupted_code(exc)) from None
    except Exception as exc:
        if not broken_pool(exc):
            raise
        typer.echo(f"error: a worker process died; finished chunks are kept in {partial}; run again with --resume", err=True)
        raise typer.Exit(1) from None
    wall = time.perf_counter() - t0
    if not quiet:
        _run_summary(result, cfg, wall, "Dask" if (dask or scheduler) else f"{result.workers} worker(s)", partial, output)
    if strict:
        from schedgen.cli.simulate import strict_exit as simulation_strict_exit

        _strict_exit(result.designs, result.margins)
        simulation_strict_exit(result.simulations)


def _run_summary(result, cfg, wall: float, where: str, partial: Path, output: Path) -> None:  # type: ignore[no-untyped-def]
    """What ``run`` prints without ``-q``: the stage summaries, the timing table and the notes."""
    timing = {t.stage: t for t in result.timings}
    _trim_summary(result.env, timing["trim"].seconds)
    if result.designs:
        _design_summary(result.designs, timing["design"].seconds)
        _margins_summary(result.env, result.designs, result.margins, cfg.margins, timing["margins"].seconds)
    if result.simulations:
        from schedgen.cli.simulate import simulation_summary

        for line in simulation_summary(result.simulations):
            typer.echo(line)
    typer.echo(f"chunks: {result.chunks} on {where}" + (f", {result.resumed} resumed from {partial}" if result.resumed else ""))
    rows = [[t.stage, f"{t.seconds:.3f}", t.points, f"{t.rate:.0f}"] for t in result.timings]
    rows.append(["total (wall)", f"{wall:.3f}", "", ""])
    print_table("stages", ["stage", "time (s)", "points", "points/s"], rows, numeric=(1, 2, 3),
                caption="stage times are summed over workers")
    typer.echo(f"wrote {output}")
    _notes(result.notes)
