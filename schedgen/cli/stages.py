"""The ``schedgen`` command line: thin typer commands over :mod:`schedgen.run.pipeline`.

Every :class:`~schedgen.errors.SchedgenError` becomes one line on stderr and exit code 1.
"""

from __future__ import annotations

import collections
import sys
import time
from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer

from schedgen import __version__
from schedgen.errors import SchedgenError
from schedgen.schedule.file import grid_location, reason_pattern

app = typer.Typer(
    name="schedgen",
    help="Gain-scheduled model-following LQR PI design over a flight envelope.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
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


class _Progress:
    """A one-line progress indicator on stderr, redrawn at most five times a second."""

    def __init__(self, label: str, quiet: bool) -> None:
        self.label, self.quiet, self.last = label, quiet, 0.0

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        if self.quiet or (now - self.last < 0.2 and done < total):
            return
        self.last = now
        sys.stderr.write(f"\r{self.label}: {done}/{total} points")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _fail(exc: SchedgenError) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(1)


def _reason_classes(reasons: list[str]) -> list[tuple[str, int]]:
    """Count infeasibility reasons with the numbers masked, most common first."""
    counter: collections.Counter[str] = collections.Counter()
    for text in reasons:
        for part in text.split("; "):
            counter[reason_pattern(part)] += 1
    return counter.most_common()


def _trim_summary(env, seconds: float) -> None:  # type: ignore[no-untyped-def]
    total = env.feasible.size
    ok = int(env.feasible.sum())
    typer.echo(f"trim: {ok}/{total} points feasible in {seconds:.2f} s ({total / max(seconds, 1e-9):.0f} points/s)")
    reasons = [r for r, f in zip(env.reason.ravel(), env.feasible.ravel()) if not f]
    for text, count in _reason_classes(reasons)[:8]:
        typer.echo(f"  {count:6d} x {text}")


Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="No progress output.")]


@app.command()
def trim(
    config: Annotated[Path, typer.Argument(help="Configuration file (TOML).")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Schedule file to write (HDF5).")],
    workers: Workers = None,
    quiet: Quiet = False,
) -> None:
    """Trim and linearize the model over the envelope grid and write FILE.h5."""
    from schedgen.run import pipeline

    try:
        cfg = pipeline.load_config(config)
        t0 = time.perf_counter()
        env = pipeline.trim_envelope(cfg, progress=_Progress("trim", quiet), workers=workers or pipeline.default_workers())
        pipeline.write_trim(env, output)
    except SchedgenError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        typer.echo("\ninterrupted: nothing was written", err=True)
        raise typer.Exit(130) from None
    _trim_summary(env, time.perf_counter() - t0)
    typer.echo(f"wrote {output}")


ConfigOption = Annotated[
    Optional[Path], typer.Option("--config", "-c", help="Config whose [[design]]/[margins] replace the one stored in the file.")
]


def _analysis(path: Path, config: Optional[Path]):  # type: ignore[no-untyped-def]
    from schedgen.config import read_text
    from schedgen.run import pipeline

    env = pipeline.read_envelope(path)
    text = read_text(config) if config is not None else env.config_text
    loops, margins = pipeline.parse_analysis(text, env)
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
) -> None:
    """Design the LQR PI loops at every feasible point and add them to FILE.h5 (replacing any)."""
    from schedgen.run import pipeline

    try:
        env, loops, _, text = _analysis(schedule_file, config)
        if not loops:
            raise SchedgenError("design: the config has no [[design]] tables; nothing to design")
        t0 = time.perf_counter()
        designs = pipeline.design_envelope(env, loops)
        pipeline.write_design(schedule_file, env, designs, text)
    except SchedgenError as exc:
        _fail(exc)
    _design_summary(designs, time.perf_counter() - t0)
    typer.echo(f"wrote {schedule_file}")


def _margins_summary(env, designs, results, spec, seconds: float, limit: int = 20) -> None:  # type: ignore[no-untyped-def]
    req = spec.requirements
    typer.echo(f"margins: requirement +-{req.gain_margin_db:g} dB, +-{req.phase_margin_deg:g} deg")
    for d, res in zip(designs, results):
        designed = int(d.result.designed.sum())
        ok = int(res.meets_requirements.sum())
        typer.echo(f"margins '{d.result.name}': {ok}/{designed} designed points meet the requirement")
        for failure in res.failures[:limit]:
            text = str(failure).split(": ", 1)[1]
            typer.echo(f"  FAIL [{grid_location(env, failure.point)}] {text}")
        if len(res.failures) > limit:
            typer.echo(f"  ... and {len(res.failures) - limit} more (all in /margins/{d.result.name}/failures)")
    n = sum(int(d.result.designed.sum()) for d in designs)
    typer.echo(f"margins: {len(designs)} loop(s) in {seconds:.2f} s ({n / max(seconds, 1e-9):.0f} loop-points/s)")


@app.command()
def margins(
    schedule_file: Annotated[Path, typer.Argument(help="Schedule file with a design ('schedgen design').")],
    config: ConfigOption = None,
) -> None:
    """Compute stability margins of every designed loop and add them to FILE.h5 (replacing any)."""
    from schedgen.run import pipeline

    try:
        env, loops, spec, text = _analysis(schedule_file, config)
        designs = pipeline.read_designs(schedule_file, env, loops)
        t0 = time.perf_counter()
        results = pipeline.margins_envelope(designs, spec)
        pipeline.write_margins(schedule_file, env, designs, results, spec, text)
    except SchedgenError as exc:
        _fail(exc)
    _margins_summary(env, designs, results, spec, time.perf_counter() - t0)
    typer.echo(f"wrote {schedule_file}")


Workers = Annotated[
    Optional[int], typer.Option("--workers", "-j", min=1, help="Worker processes (default: all cores). Results do not depend on it.")
]


@app.command()
def run(
    config: Annotated[Path, typer.Argument(help="Configuration file (TOML).")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Schedule file to write (HDF5).")],
    workers: Workers = None,
    resume: Annotated[bool, typer.Option("--resume", help="Finish an interrupted run of the same config, keeping its finished chunks.")] = False,
    dask: Annotated[bool, typer.Option("--dask", help="Distribute chunks on a local Dask cluster (pip install 'schedgen\\[dask]').")] = False,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="Distribute chunks on the Dask scheduler at this address.")] = None,
    chunk_points: Annotated[int, typer.Option("--chunk-points", min=1, help="Grid points per chunk (the unit of parallel and resumable work).")] = 256,
    quiet: Quiet = False,
) -> None:
    """The whole pipeline: trim -> linearize -> design -> margins, into one FILE.h5."""
    from concurrent.futures.process import BrokenProcessPool

    from schedgen.run import pipeline

    n_workers = workers or pipeline.default_workers()
    partial = pipeline.partial_directory(output)
    try:
        cfg = pipeline.load_config(config)
        t0 = time.perf_counter()
        result = pipeline.run(cfg, output, progress=_Progress("run", quiet), workers=n_workers, resume=resume,
                              dask=dask, scheduler=scheduler, chunk_points=chunk_points)
    except SchedgenError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        typer.echo(f"\ninterrupted: finished chunks are kept in {partial}; run again with --resume to finish", err=True)
        raise typer.Exit(130) from None
    except BrokenProcessPool:
        typer.echo(f"error: a worker process died; finished chunks are kept in {partial}; run again with --resume", err=True)
        raise typer.Exit(1) from None
    wall = time.perf_counter() - t0
    timing = {t.stage: t for t in result.timings}
    _trim_summary(result.env, timing["trim"].seconds)
    if result.designs:
        _design_summary(result.designs, timing["design"].seconds)
        _margins_summary(result.env, result.designs, result.margins, cfg.margins, timing["margins"].seconds)
    where = "Dask" if (dask or scheduler) else f"{result.workers} worker(s)"
    typer.echo(f"chunks: {result.chunks} on {where}" + (f", {result.resumed} resumed from {partial}" if result.resumed else ""))
    typer.echo("stage              time (s)   points   points/s   (stage times are summed over workers)")
    for t in result.timings:
        typer.echo(f"{t.stage:<18} {t.seconds:8.3f} {t.points:8d} {t.rate:10.0f}")
    typer.echo(f"{'total (wall)':<18} {wall:8.3f}")
    typer.echo(f"wrote {output}")
