"""``schedgen simulate``: fly the scheduled law on the nonlinear model and store the metrics.

Thin wrapper over :func:`schedgen.run.pipeline.simulate_envelope`; :func:`register` adds the
command to the ``schedgen`` typer app. Every :class:`~schedgen.errors.SchedgenError` becomes one
line ``error: ...`` on stderr and exit code 1, and the file is left untouched.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any, Optional

import numpy as np
import typer

from schedgen.cli.exit_codes import (
    REQUIREMENTS_NOT_MET,
    OptionValueError,
    Quiet,
    fail,
    option_number,
)
from schedgen.cli.progress import StageProgress
from schedgen.errors import ConfigError, SchedgenError

__all__ = ["register", "simulation_summary", "parse_history", "SampleProgress", "strict_exit"]


class SampleProgress:
    """Progress of every scenario's flight in samples (a rich bar on a terminal, plain lines in logs).

    Parameters
    ----------
    quiet : bool
        Draw nothing.
    """

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.bars: dict[str, StageProgress] = {}

    def __call__(self, name: str, done: int, total: int) -> None:
        if name not in self.bars:
            self.bars[name] = StageProgress(f"simulate '{name}'", self.quiet, unit="samples")
        self.bars[name](done, total)

    def close(self) -> None:
        """Stop every bar (the CLI calls it when the stage ends or is interrupted)."""
        for bar in self.bars.values():
            bar.close()


def strict_exit(results: list[Any]) -> None:
    """``--strict``: exit code 3 when any flown point of any scenario stopped or misses its requirements.

    Parameters
    ----------
    results : list of ScenarioResult
        What :func:`schedgen.run.pipeline.simulate_envelope` returned.
    """
    n = sum(len(r.failures) for r in results)
    if n:
        typer.echo(f"strict: {n} simulated point(s) stopped or miss the requirements (exit code 3)", err=True)
        raise typer.Exit(REQUIREMENTS_NOT_MET)


def _fail(exc: SchedgenError) -> None:
    fail(exc)


def parse_history(item: str, axes: dict[str, tuple[float, float, str]]) -> Any:
    """``"7"`` -> point index 7; ``"altitude=10000,airspeed=500"`` -> the nearest point to it."""
    text = item.strip()
    if text.isascii() and text.isdigit():
        return int(text)
    point: dict[str, float] = {}
    for part in text.split(","):
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep or name not in axes:
            raise OptionValueError(f"simulate: --histories {item!r}: expected a point index or {','.join(f'{a}=VALUE' for a in axes)}")
        point[name] = option_number(value, f"simulate: --histories {item!r}: {name}")
    missing = [a for a in axes if a not in point]
    if missing:
        raise ConfigError(f"simulate: --histories {item!r}: missing {missing}")
    for a, v in point.items():
        lo, hi, unit = axes[a][:3]
        if not lo <= v <= hi:
            raise ConfigError(f"simulate: --histories {item!r}: {a} {v:g} is outside the grid [{lo:g}, {hi:g}] {unit}".rstrip())
    return point


def _span(a: np.ndarray, fmt: str = ".3g") -> str:
    a = a[np.isfinite(a)]
    return f"{a.min():{fmt}}-{a.max():{fmt}}" if a.size else "n/a"


def simulation_summary(results: list[Any], limit: int = 20) -> list[str]:
    """Per scenario: completion, requirement, the range of each commanded output's metrics and the
    failing points (like the margins summary)."""
    lines = []
    for r in results:
        M, sc = r.metrics, r.scenario
        flown, done, ok = int(M["flown"].sum()), int(M["completed"].sum()), int(M["meets_requirements"].sum())
        req = sc.requirements
        need = ", ".join(x for x in (f"rise time <= {req.rise_time_ratio:g} x reference" if req.rise_time_ratio else "",
                                     f"peak tracking error <= {req.tracking_error:g} x amplitude" if req.tracking_error else "") if x)
        verdict = f", {ok} meet the requirements ({need})" if need else " (no requirements)"
        lines.append(f"simulate '{sc.name}' ({sc.where if isinstance(sc.where, str) else f'{len(sc.where)} point(s)'}, "
                     f"{sc.duration:g} s at {sc.rate:g} Hz): {done}/{flown} flown points complete{verdict} [{r.seconds:.2f} s]")
        for j, y in enumerate(r.regulated):
            unit = r.units.get(y, "")
            if r.commanded[j]:
                rt, rr = M["rise_time"][:, j], M["reference_rise_time"][:, j]
                te = M["tracking_error_peak"][:, j]
                fin = np.isfinite(rt)
                never = int((~fin & M["completed"]).sum())
                rise = f"rise time {_span(rt)} s" + (f" ({never} completed point(s) never reach 90 %)" if never else "") \
                    if fin.any() else "never reaches 90 % of the command"
                lines.append(f"  {y}: {rise}, reference model {_span(rr)} s"
                             + f"; peak tracking error {_span(te)} x amplitude")
            elif np.isfinite(M["peak_error"][:, j]).any():
                lines.append(f"  {y} (not commanded): peak deviation from its reference up to "
                             f"{np.nanmax(M['peak_error'][:, j]):.3g} {unit}".rstrip())  # finite entries exist
        fails = r.failures
        for i, text in fails[:limit]:
            lines.append(f"  FAIL [{r.location(i)}] {text}")
        if len(fails) > limit:
            lines.append(f"  ... and {len(fails) - limit} more (all in /simulation/{sc.name}/failures)")
    return lines


def register(app: typer.Typer) -> None:
    """Add ``simulate`` to ``app``."""

    @app.command()
    def simulate(
        schedule_file: Annotated[Path, typer.Argument(help="Schedule file with designs (schedgen design).")],
        config: Annotated[Optional[Path], typer.Option("--config", "-c", help="Config whose [[simulate]], [rate_limits] and [margins.actuators] replace the stored ones.")] = None,
        histories: Annotated[Optional[list[str]], typer.Option("--histories", help="Store the time history of this point in every scenario: an index or altitude=A,airspeed=V (repeatable).")] = None,
        scenario: Annotated[Optional[list[str]], typer.Option("--scenario", "-s", help="Only this scenario (repeatable; default: all, replacing /simulation); the file's other scenarios are kept.")] = None,
        limit: Annotated[int, typer.Option(min=0, help="Failing points listed per scenario at most.")] = 20,
        quiet: Quiet = False,
        strict: Annotated[bool, typer.Option("--strict", help="Exit code 3 when a flown point stops or misses the scenario's requirements (the file is still written).")] = False,
    ) -> None:
        """Fly the scheduled law on the nonlinear model ([[simulate]] scenarios) and add /simulation to FILE.h5 (replacing any)."""
        import h5py

        from schedgen.config import (
            check_same_envelope,
            parse_config,
            parse_simulate_sections,
            read_text,
        )
        from schedgen.run import pipeline
        from schedgen.schedule.file import check_model_names, design_ids
        from schedgen.safe_io import check_output
        from schedgen.schedule.lookup import open_schedule

        try:
            sched = open_schedule(schedule_file)  # validated: the designs the flights will use
            with h5py.File(schedule_file, "r") as f:
                flown_designs = design_ids(f)
            if not sched.config_text.strip():
                raise ConfigError(f"simulate: '{schedule_file}' has no stored configuration; the model to fly is unknown")
            try:
                cfg = parse_config(sched.config_text, base_dir=schedule_file.parent)
            except SchedgenError as exc:
                raise ConfigError(f"simulate: the model to fly comes from the configuration stored in '{schedule_file}', "
                                  f"which cannot be used: {exc}") from None
            axes = {a: (float(v[0]), float(v[-1]), sched.axis_units[a], len(v)) for a, v in sched.breakpoints.items()}
            extra = [parse_history(h, axes) for h in histories or []]  # a bad option value before anything else
            model0 = cfg.model(**{a.name: float(a.values[0]) for a in cfg.axes[2:]})
            check_model_names(schedule_file, model0, "simulate")  # the law flies the model by the file's names
            if config is not None:
                loops = [sched.loop(n) for n in sched.loops]
                text = read_text(config)
                check_same_envelope(text, sched.config_text, f"simulate: --config '{config}'")  # another [grid] would not be flown
                margins, rates, scenarios = parse_simulate_sections(text, model0, loops, axes)
                cfg = dataclasses.replace(cfg, margins=margins, rate_limits=rates, simulate=scenarios)
            chosen = list(cfg.simulate)
            if not chosen:
                raise ConfigError("simulate: the config has no [[simulate]] tables; nothing to fly")
            if scenario:
                unknown = [s for s in scenario if s not in [c.name for c in chosen]]
                if unknown:
                    raise ConfigError(f"simulate: --scenario {unknown[0]!r} unknown; expected one of {[c.name for c in chosen]}")
                chosen = [c for c in chosen if c.name in scenario]
            if not chosen:
                raise ConfigError("simulate: the config has no [[simulate]] tables; nothing to fly")
            env = pipeline.read_envelope(schedule_file)
            check_output(schedule_file)  # replaced in place: not read-only, its directory writable (before the flights)
            results = pipeline.simulate_envelope(cfg, env, sched, chosen, extra, progress=SampleProgress(quiet))
            pipeline.write_simulation(schedule_file, results, config.read_text() if config is not None else sched.config_text,
                                      keep_others=bool(scenario), flown_designs=flown_designs)
        except SchedgenError as exc:
            _fail(exc)
        if not quiet:
            for line in simulation_summary(results, limit):
                typer.echo(line)
            typer.echo(f"wrote {schedule_file}")
        if strict:
            strict_exit(results)
